//! Where the downloaded weights live: the cache directory and the converted checkpoint in
//! it, looked up the same way by every front end (the `unicorrn` command line, which also
//! downloads into it, and the Python package), with the same message when it is empty.

use std::ffi::OsString;
use std::fmt;
use std::path::{Path, PathBuf};

/// The released checkpoint's file name in the cache, as downloaded.
pub const PTH_FILE_NAME: &str = "UniCorrn_Large_Stage2.pth";

/// The converted checkpoint's file name in the cache: what loads without `--weights`.
pub const WEIGHTS_FILE_NAME: &str = "UniCorrn_Large_Stage2.safetensors";

/// Environment variable that overrides the cache directory.
pub const CACHE_DIR_ENV: &str = "UNICORRN_CACHE_DIR";

/// None of `$UNICORRN_CACHE_DIR`, `$XDG_CACHE_HOME` and `$HOME` is set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NoCacheDir;

impl fmt::Display for NoCacheDir {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "no cache directory: none of {CACHE_DIR_ENV}, XDG_CACHE_HOME and HOME is set; \
             set {CACHE_DIR_ENV} to a writable directory"
        )
    }
}

impl std::error::Error for NoCacheDir {}

/// The cache directory: `$UNICORRN_CACHE_DIR`, else `$XDG_CACHE_HOME/unicorrn`, else
/// `$HOME/.cache/unicorrn`. It need not exist yet.
///
/// # Errors
/// [`NoCacheDir`] when none of the three is set.
pub fn default_cache_dir() -> Result<PathBuf, NoCacheDir> {
    cache_dir_from(|name| std::env::var_os(name))
}

/// [`default_cache_dir`] over any environment, so that tests need not change the real one.
/// Empty values count as unset, and a relative `XDG_CACHE_HOME` is ignored (XDG spec).
///
/// # Errors
/// [`NoCacheDir`] when none of the three is set.
pub fn cache_dir_from(var: impl Fn(&str) -> Option<OsString>) -> Result<PathBuf, NoCacheDir> {
    let set = |name| var(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(dir) = set(CACHE_DIR_ENV) {
        return Ok(dir);
    }
    if let Some(xdg) = set("XDG_CACHE_HOME").filter(|p| p.is_absolute()) {
        return Ok(xdg.join("unicorrn"));
    }
    if let Some(home) = set("HOME") {
        return Ok(home.join(".cache").join("unicorrn"));
    }
    Err(NoCacheDir)
}

/// The converted checkpoint in `cache_dir`, if a download has completed there.
pub fn cached_weights(cache_dir: &Path) -> Option<PathBuf> {
    let path = cache_dir.join(WEIGHTS_FILE_NAME);
    path.is_file().then_some(path)
}

/// `<pth>.part`: a download in progress.
pub fn part_path(pth: &Path) -> PathBuf {
    let mut name = pth.as_os_str().to_owned();
    name.push(".part");
    PathBuf::from(name)
}

/// What a front end that needs weights says when none are given and none are cached.
pub fn missing_weights_hint(cache_dir: &Path) -> String {
    let resume = if part_path(&cache_dir.join(PTH_FILE_NAME)).is_file() {
        " (a partial download is there; it resumes)"
    } else {
        ""
    };
    format!(
        "no weights given and none cached in `{}`: run `unicorrn download`{resume} \
         (600 M parameters, at least 2.4 GB; CC BY-NC-SA 4.0) or pass --weights FILE",
        cache_dir.display()
    )
}
