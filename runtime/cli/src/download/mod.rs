//! `unicorrn download`: the released stage-2 checkpoint, fetched into a cache directory and
//! converted to safetensors once, so that later commands load it memory-mapped.
//!
//! * [`default_cache_dir`]: where the cache lives (`$UNICORRN_CACHE_DIR`, then the XDG cache).
//! * [`cached_weights`] / [`missing_weights_hint`]: what commands without `--weights` use, and
//!   the exact command to run when nothing is cached.
//! * [`download`]: streams into `<name>.part` (progress bar, resume with `Range`, size check),
//!   renames it when complete, converts it next to it ([`DownloadReport`], [`DownloadError`]).

mod error;
mod http;

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use unicorrn_model::{ConvertReport, convert_pth_to_safetensors};

pub use error::DownloadError;
use http::fetch;

/// Where the authors publish the LARGE stage-2 checkpoint (official README).
pub const RELEASED_URL: &str =
    "https://huggingface.co/prajnan/unicorrn/resolve/main/UniCorrn_Large_Stage2.pth";

/// The cache's file names and lookup live in the model crate, shared with the Python package.
pub use unicorrn_model::cache::{
    CACHE_DIR_ENV, PTH_FILE_NAME, WEIGHTS_FILE_NAME, cached_weights, missing_weights_hint,
};
use unicorrn_model::cache::{NoCacheDir, part_path};

/// The cache directory: `$UNICORRN_CACHE_DIR`, else `$XDG_CACHE_HOME/unicorrn`, else
/// `$HOME/.cache/unicorrn` ([`unicorrn_model::cache::default_cache_dir`]). It need not exist yet.
///
/// # Errors
/// [`DownloadError::NoCacheDir`] when none of the three is set.
pub fn default_cache_dir() -> Result<PathBuf, DownloadError> {
    unicorrn_model::cache::default_cache_dir().map_err(|NoCacheDir| DownloadError::NoCacheDir)
}

/// What to fetch, where to, and how.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DownloadOptions {
    /// The checkpoint's URL (`http://` or `https://`).
    pub url: String,
    /// The cache directory, created if missing.
    pub cache_dir: PathBuf,
    /// The `.pth` file name in the cache; the converted file takes the `.safetensors` extension.
    pub file_name: String,
    /// The checkpoint's size in bytes, when known in advance: checked before and after.
    pub expected_size: Option<u64>,
    /// Draw a progress bar on stderr (only when stderr is a terminal).
    pub progress: bool,
    /// Keep the `.pth` after conversion (otherwise it is deleted).
    pub keep_pth: bool,
}

impl DownloadOptions {
    /// The released checkpoint into `cache_dir`, with a progress bar, deleting the `.pth`.
    pub fn released(cache_dir: PathBuf) -> Self {
        Self {
            url: RELEASED_URL.to_owned(),
            cache_dir,
            file_name: PTH_FILE_NAME.to_owned(),
            expected_size: None,
            progress: true,
            keep_pth: false,
        }
    }
}

/// What [`download`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DownloadReport {
    /// The converted checkpoint.
    pub weights: PathBuf,
    /// The downloaded `.pth`, when kept.
    pub pth: Option<PathBuf>,
    /// The converted checkpoint was already in the cache: nothing was fetched or converted.
    pub already_cached: bool,
    /// Bytes received by this call.
    pub downloaded: u64,
    /// Bytes already on disk (a `.part` or a complete `.pth`) before this call.
    pub resumed_from: u64,
    /// The checkpoint's size in bytes (0 when `already_cached`).
    pub total: u64,
    /// The conversion (`None` when `already_cached`).
    pub convert: Option<ConvertReport>,
}

/// Fetches `opts.url` into `opts.cache_dir` and converts it to safetensors.
///
/// Steps, each safe to interrupt: stream into `<file_name>.part` (resumed with `Range` when it
/// exists; a server ignoring the range restarts it from zero); check its size against the
/// server's total and `expected_size`; rename it to `<file_name>`; convert into a temporary
/// file renamed to `<stem>.safetensors`; delete the `.pth` unless `keep_pth`. When the
/// converted file is already there, nothing is done; when the `.pth` is, only the conversion.
///
/// # Errors
/// [`DownloadError`] naming the failing step; an interrupted body leaves the `.part` to resume.
pub fn download(opts: &DownloadOptions) -> Result<DownloadReport, DownloadError> {
    let pth = opts.cache_dir.join(checked_file_name(opts)?);
    let weights = pth.with_extension("safetensors");
    if weights.is_file() {
        return Ok(DownloadReport {
            pth: pth.is_file().then_some(pth),
            weights,
            already_cached: true,
            downloaded: 0,
            resumed_from: 0,
            total: 0,
            convert: None,
        });
    }
    fs::create_dir_all(&opts.cache_dir).map_err(|error| DownloadError::Io {
        path: opts.cache_dir.clone(),
        error,
    })?;

    let fetched = fetch_once(opts, &pth)?;
    let convert = convert(&pth, &weights)?;
    let kept = if opts.keep_pth {
        Some(pth)
    } else {
        remove(&pth)?;
        None
    };
    Ok(DownloadReport {
        weights,
        pth: kept,
        already_cached: false,
        downloaded: fetched.downloaded,
        resumed_from: fetched.resumed_from,
        total: fetched.total,
        convert: Some(convert),
    })
}

/// `opts.file_name`, refused unless it is one plain file name (no directory part).
fn checked_file_name(opts: &DownloadOptions) -> Result<&Path, DownloadError> {
    let name = Path::new(&opts.file_name);
    if opts.file_name.is_empty() || name.file_name() != Some(name.as_os_str()) {
        return Err(DownloadError::BadFileName {
            name: opts.file_name.clone(),
        });
    }
    Ok(name)
}

/// The `.pth` at `pth`: fetched through its `.part` and renamed when complete, or, when a
/// previous run completed the download but not the conversion, the file already there.
fn fetch_once(opts: &DownloadOptions, pth: &Path) -> Result<Fetched, DownloadError> {
    if pth.is_file() {
        let size = file_size(pth)?;
        check_expected(pth, opts.expected_size, size)?;
        return Ok(Fetched {
            downloaded: 0,
            resumed_from: size,
            total: size,
        });
    }
    let part = part_path(pth);
    let fetched = fetch(opts, &part)?;
    rename(&part, pth)?;
    Ok(fetched)
}

/// The byte counts of one completed fetch.
struct Fetched {
    downloaded: u64,
    resumed_from: u64,
    total: u64,
}

/// Converts `pth` into a temporary file, renamed to `weights` only when complete.
fn convert(pth: &Path, weights: &Path) -> Result<ConvertReport, DownloadError> {
    let tmp = weights.with_extension("safetensors.tmp");
    match convert_pth_to_safetensors(pth, &tmp) {
        Ok(report) => {
            rename(&tmp, weights)?;
            Ok(report)
        }
        Err(error) => {
            // A half-written temporary file is useless; failing to remove it changes nothing.
            let _ = fs::remove_file(&tmp);
            Err(DownloadError::Convert {
                pth: pth.to_path_buf(),
                error,
            })
        }
    }
}

/// `SizeMismatch` unless `expected` is unset or equals `actual`.
fn check_expected(path: &Path, expected: Option<u64>, actual: u64) -> Result<(), DownloadError> {
    match expected {
        Some(expected) if expected != actual => Err(DownloadError::SizeMismatch {
            path: path.to_path_buf(),
            expected,
            actual,
        }),
        _ => Ok(()),
    }
}

fn io_error(path: &Path, error: io::Error) -> DownloadError {
    DownloadError::Io {
        path: path.to_path_buf(),
        error,
    }
}

fn file_size(path: &Path) -> Result<u64, DownloadError> {
    fs::metadata(path)
        .map(|m| m.len())
        .map_err(|error| io_error(path, error))
}

fn rename(from: &Path, to: &Path) -> Result<(), DownloadError> {
    fs::rename(from, to).map_err(|error| io_error(to, error))
}

fn remove(path: &Path) -> Result<(), DownloadError> {
    fs::remove_file(path).map_err(|error| io_error(path, error))
}

#[cfg(test)]
mod tests;
