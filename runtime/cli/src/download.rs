//! `unicorrn download`: the released stage-2 checkpoint, fetched into a cache directory and
//! converted to safetensors once, so that later commands load it memory-mapped.
//!
//! * [`default_cache_dir`]: where the cache lives (`$UNICORRN_CACHE_DIR`, then the XDG cache).
//! * [`cached_weights`] / [`missing_weights_hint`]: what commands without `--weights` use, and
//!   the exact command to run when nothing is cached.
//! * [`download`]: streams into `<name>.part` (progress bar, resume with `Range`, size check),
//!   renames it when complete, converts it next to it ([`DownloadReport`], [`DownloadError`]).

use std::ffi::OsString;
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, IsTerminal as _, Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use unicorrn_model::{ConvertReport, PthError, convert_pth_to_safetensors};

/// Where the authors publish the LARGE stage-2 checkpoint (official README).
pub const RELEASED_URL: &str =
    "https://huggingface.co/prajnan/unicorrn/resolve/main/UniCorrn_Large_Stage2.pth";

/// The downloaded checkpoint's file name in the cache.
pub const PTH_FILE_NAME: &str = "UniCorrn_Large_Stage2.pth";

/// The converted checkpoint's file name in the cache: what commands load.
pub const WEIGHTS_FILE_NAME: &str = "UniCorrn_Large_Stage2.safetensors";

/// Environment variable that overrides the cache directory.
pub const CACHE_DIR_ENV: &str = "UNICORRN_CACHE_DIR";

/// A stalled connection fails after this long without a byte, keeping the `.part` to resume.
const READ_TIMEOUT: Duration = Duration::from_secs(60);

/// Connecting (DNS, TCP, TLS) gives up after this long.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// Bytes read from the socket per write to the `.part` file.
const CHUNK: usize = 1 << 20;

/// The progress bar: bytes so far, total, rate and time left.
const BAR_TEMPLATE: &str = "{wide_bar} {bytes}/{total_bytes} {bytes_per_sec} ETA {eta} {msg}";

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
            Self::NoCacheDir => write!(
                f,
                "no cache directory: none of {CACHE_DIR_ENV}, XDG_CACHE_HOME and HOME is set; \
                 set {CACHE_DIR_ENV} to a writable directory"
            ),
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

/// The cache directory: `$UNICORRN_CACHE_DIR`, else `$XDG_CACHE_HOME/unicorrn`, else
/// `$HOME/.cache/unicorrn`. It need not exist yet.
///
/// # Errors
/// [`DownloadError::NoCacheDir`] when none of the three is set.
pub fn default_cache_dir() -> Result<PathBuf, DownloadError> {
    cache_dir_from(|name| std::env::var_os(name))
}

/// [`default_cache_dir`] over any environment, so that tests need not change the real one.
/// Empty values count as unset, and a relative `XDG_CACHE_HOME` is ignored (XDG spec).
fn cache_dir_from(var: impl Fn(&str) -> Option<OsString>) -> Result<PathBuf, DownloadError> {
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
    Err(DownloadError::NoCacheDir)
}

/// The converted checkpoint in `cache_dir`, if a download has completed there.
pub fn cached_weights(cache_dir: &Path) -> Option<PathBuf> {
    let path = cache_dir.join(WEIGHTS_FILE_NAME);
    path.is_file().then_some(path)
}

/// What a command that needs weights says when none are given and none are cached.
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
    let name = Path::new(&opts.file_name);
    if opts.file_name.is_empty() || name.file_name() != Some(name.as_os_str()) {
        return Err(DownloadError::BadFileName {
            name: opts.file_name.clone(),
        });
    }
    let pth = opts.cache_dir.join(name);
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

    let fetched = if pth.is_file() {
        // A previous run completed the download but not the conversion.
        let size = file_size(&pth)?;
        check_expected(&pth, opts.expected_size, size)?;
        Fetched {
            downloaded: 0,
            resumed_from: size,
            total: size,
        }
    } else {
        let part = part_path(&pth);
        let fetched = fetch(opts, &part)?;
        rename(&part, &pth)?;
        fetched
    };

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

/// The byte counts of one completed fetch.
struct Fetched {
    downloaded: u64,
    resumed_from: u64,
    total: u64,
}

/// Where the response body starts in the file, and the file's full size if the server said.
struct Plan {
    start: u64,
    total: Option<u64>,
}

/// A response to a `GET`, its body not read yet.
type Response = ureq::http::Response<ureq::Body>;

/// What one response means for the `.part`.
enum Answer {
    /// Stream the body as planned.
    Body(Plan),
    /// Not the rest of the file that was asked for: ask again for all of it.
    Restart,
    /// A 416 to a range from the `.part`'s end, which has the file's size: nothing to fetch.
    Complete,
}

/// Streams `opts.url` into `part` until it is complete and of the right size.
fn fetch(opts: &DownloadOptions, part: &Path) -> Result<Fetched, DownloadError> {
    let have = if part.is_file() { file_size(part)? } else { 0 };
    let Some((response, plan)) = start_body(opts, part, have)? else {
        // The `.part` already held the whole file.
        return Ok(Fetched {
            downloaded: 0,
            resumed_from: have,
            total: have,
        });
    };
    if let Some(total) = plan.total {
        check_expected(part, opts.expected_size, total)?;
    }
    let received = stream_body(opts, part, response, &plan)?;
    check_received(opts, part, &plan, received)?;
    Ok(Fetched {
        downloaded: received - plan.start,
        resumed_from: plan.start,
        total: received,
    })
}

/// Asks for the file from `have` on (all of it when `have` is 0) until a response has a body
/// to stream, returned with its plan; `None` when the `.part` turns out to be complete.
fn start_body(
    opts: &DownloadOptions,
    part: &Path,
    mut have: u64,
) -> Result<Option<(Response, Plan)>, DownloadError> {
    let agent = http_agent();
    // Each pass either proceeds or sets `have` to 0, and a request from 0 never loops: at most
    // two requests.
    loop {
        let response = request(&agent, &opts.url, have)?;
        match answer(opts, part, &response, have)? {
            Answer::Body(plan) => return Ok(Some((response, plan))),
            Answer::Complete => return Ok(None),
            Answer::Restart => have = 0,
        }
    }
}

/// `GET url`, with `Range: bytes=<have>-` when `have` bytes are already on disk.
fn request(agent: &ureq::Agent, url: &str, have: u64) -> Result<Response, DownloadError> {
    let mut request = agent.get(url);
    if have > 0 {
        request = request.header("Range", format!("bytes={have}-"));
    }
    request.call().map_err(|error| DownloadError::Network {
        url: url.to_owned(),
        error,
    })
}

/// Reads the status and the `Content-Length` / `Content-Range` headers of a response to a
/// request from `have`: where its body goes, a restart, a complete `.part`, or an error.
fn answer(
    opts: &DownloadOptions,
    part: &Path,
    response: &Response,
    have: u64,
) -> Result<Answer, DownloadError> {
    let url = opts.url.as_str();
    let status = response.status().as_u16();
    let header = |name: &str| {
        response
            .headers()
            .get(name)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    let content_length = header("content-length").and_then(|v| v.trim().parse::<u64>().ok());
    let content_range = header("content-range");
    match status {
        // A full body: either a fresh download or a server that ignores ranges.
        200 => Ok(Answer::Body(Plan {
            start: 0,
            total: content_length,
        })),
        206 if have > 0 => match content_range.as_deref().and_then(parse_content_range) {
            Some(ContentRange::Bytes { start, end, total })
                if start == have && end.checked_add(1) == Some(total) =>
            {
                Ok(Answer::Body(Plan {
                    start,
                    total: Some(total),
                }))
            }
            // Not the rest of the file we asked for: start again from nothing.
            _ => Ok(Answer::Restart),
        },
        206 => Err(DownloadError::BadResponse {
            url: url.to_owned(),
            problem: "HTTP 206 (partial content) to a request without a range".into(),
        }),
        416 if have > 0 => {
            // Nothing lies past `have`: the part is complete if the sizes agree.
            let total = match content_range.as_deref().and_then(parse_content_range) {
                Some(ContentRange::Unsatisfied { total }) => Some(total),
                _ => opts.expected_size,
            };
            if total == Some(have) {
                check_expected(part, opts.expected_size, have)?;
                Ok(Answer::Complete)
            } else {
                Ok(Answer::Restart)
            }
        }
        _ => Err(DownloadError::Http {
            url: url.to_owned(),
            status,
        }),
    }
}

/// Writes the body into `part` (created when the plan starts at 0, appended to otherwise),
/// advancing the progress bar; returns the bytes `part` then holds.
///
/// # Errors
/// A failed read is [`DownloadError::Interrupted`]: what was written is flushed and stays
/// for the next run to resume.
fn stream_body(
    opts: &DownloadOptions,
    part: &Path,
    mut response: Response,
    plan: &Plan,
) -> Result<u64, DownloadError> {
    let mut file = if plan.start == 0 {
        File::create(part)
    } else {
        OpenOptions::new().append(true).open(part)
    }
    .map_err(|error| io_error(part, error))?;
    let bar = progress_bar(opts.progress, plan.total, plan.start);
    let mut have = plan.start;
    let mut reader = response.body_mut().as_reader();
    let mut buf = vec![0u8; CHUNK];
    loop {
        let n = match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => {
                bar.abandon();
                // Whatever was written stays for the next run; a failing flush is the bigger news.
                file.sync_all().map_err(|error| io_error(part, error))?;
                return Err(interrupted(opts, part, plan, have, e));
            }
        };
        file.write_all(&buf[..n])
            .map_err(|error| io_error(part, error))?;
        have += n as u64;
        bar.set_position(have);
    }
    file.sync_all().map_err(|error| io_error(part, error))?;
    bar.finish();
    Ok(have)
}

/// The sizes of a body read to its end (`have` bytes in `part`): short of the server's total
/// is an interruption (the `.part` stays to resume); longer, or complete but not
/// `expected_size`, is a wrong file, deleted.
fn check_received(
    opts: &DownloadOptions,
    part: &Path,
    plan: &Plan,
    have: u64,
) -> Result<(), DownloadError> {
    match plan.total {
        Some(total) if have < total => {
            let error = io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the server closed the connection early",
            );
            return Err(interrupted(opts, part, plan, have, error));
        }
        Some(total) if have > total => {
            remove(part)?;
            return Err(DownloadError::SizeMismatch {
                path: part.to_path_buf(),
                expected: total,
                actual: have,
            });
        }
        _ => {}
    }
    if let Some(expected) = opts.expected_size.filter(|&e| e != have) {
        // Complete but wrong: resuming it could never succeed.
        remove(part)?;
        return Err(DownloadError::SizeMismatch {
            path: part.to_path_buf(),
            expected,
            actual: have,
        });
    }
    Ok(())
}

/// The body stopped at `have` bytes: the `.part` is kept for the next run to resume.
fn interrupted(
    opts: &DownloadOptions,
    part: &Path,
    plan: &Plan,
    have: u64,
    error: io::Error,
) -> DownloadError {
    DownloadError::Interrupted {
        url: opts.url.clone(),
        part: part.to_path_buf(),
        have,
        total: plan.total,
        error,
    }
}

/// A blocking HTTP client on rustls with the ring provider and the bundled web roots; HTTP
/// error statuses come back as responses so that 206/416 can be told apart from failures.
fn http_agent() -> ureq::Agent {
    #[allow(
        deprecated,
        reason = "rustls 0.23.48 deprecates ring's provider for lacking post-quantum key \
                  exchange, but ring is the workspace's choice (no C/cmake build) and has no other"
    )]
    let provider = rustls::crypto::ring::default_provider();
    let tls = ureq::tls::TlsConfig::builder()
        .provider(ureq::tls::TlsProvider::Rustls)
        .unversioned_rustls_crypto_provider(Arc::new(provider))
        .build();
    ureq::Agent::config_builder()
        .tls_config(tls)
        .http_status_as_error(false)
        .timeout_connect(Some(CONNECT_TIMEOUT))
        .timeout_per_read(Some(READ_TIMEOUT))
        .user_agent(concat!("unicorrn/", env!("CARGO_PKG_VERSION")))
        .build()
        .new_agent()
}

/// A `Content-Range` header of a byte range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ContentRange {
    /// `bytes start-end/total` (end inclusive); an unknown total (`*`) is not accepted.
    Bytes { start: u64, end: u64, total: u64 },
    /// `bytes */total`, sent with 416.
    Unsatisfied { total: u64 },
}

/// Parses `bytes a-b/n` or `bytes */n`; anything else is `None`.
fn parse_content_range(value: &str) -> Option<ContentRange> {
    let rest = value.trim().strip_prefix("bytes")?.trim_start();
    let (range, total) = rest.split_once('/')?;
    let total = total.trim().parse().ok()?;
    if range.trim() == "*" {
        return Some(ContentRange::Unsatisfied { total });
    }
    let (start, end) = range.split_once('-')?;
    let (start, end) = (start.trim().parse().ok()?, end.trim().parse().ok()?);
    (start <= end && end < total).then_some(ContentRange::Bytes { start, end, total })
}

/// A progress bar on stderr, or a hidden one when not wanted or not on a terminal.
fn progress_bar(enabled: bool, total: Option<u64>, position: u64) -> ProgressBar {
    if !enabled || !io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = total.map_or_else(ProgressBar::no_length, ProgressBar::new);
    if let Ok(style) = ProgressStyle::with_template(BAR_TEMPLATE) {
        bar.set_style(style);
    }
    bar.set_position(position);
    // The bytes already on disk did not arrive at this run's rate.
    bar.reset_eta();
    bar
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

/// `<pth>.part`: the download in progress.
fn part_path(pth: &Path) -> PathBuf {
    let mut name = pth.as_os_str().to_owned();
    name.push(".part");
    PathBuf::from(name)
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
mod tests {
    use super::*;

    use std::io::BufRead as _;
    use std::io::BufReader;
    use std::net::{TcpListener, TcpStream};
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};

    use unicorrn_model::SafetensorsFile;
    use unicorrn_model::WeightSource as _;

    /// The tiny fixture directory: `UNICORRN_FIXTURE_DIR`, else `shared/fixtures/tiny` next to
    /// the repository. Panics (never skips) when the checkpoint is not there.
    fn fixture_dir() -> PathBuf {
        let dir = std::env::var_os("UNICORRN_FIXTURE_DIR").map_or_else(
            || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/tiny"),
            PathBuf::from,
        );
        for file in ["checkpoint.pth", "weights.safetensors"] {
            assert!(
                dir.join(file).is_file(),
                "fixture `{file}` not found in `{}` (set UNICORRN_FIXTURE_DIR to the tiny fixture \
                 directory)",
                dir.display()
            );
        }
        dir
    }

    fn fixture_checkpoint() -> Vec<u8> {
        fs::read(fixture_dir().join("checkpoint.pth")).expect("read the fixture checkpoint")
    }

    /// How the test server misbehaves.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    enum Mode {
        /// Honours `Range` (206, or 416 past the end).
        Ranges,
        /// The first response promises the whole file and closes after half; then `Ranges`.
        HalfThenRanges,
        /// Always 200 with the whole file.
        IgnoresRange,
        /// Always 404.
        NotFound,
        /// Always 200 promising the whole file and closing 100 bytes short.
        Short,
    }

    /// A one-file HTTP/1.1 server on 127.0.0.1, one connection at a time, `Connection: close`.
    struct Server {
        url: String,
        /// The `Range` header of every request, in order.
        ranges: Arc<Mutex<Vec<Option<String>>>>,
    }

    impl Server {
        fn start(body: Vec<u8>, mode: Mode) -> Self {
            let listener = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
            let addr = listener.local_addr().expect("local address");
            let ranges = Arc::new(Mutex::new(Vec::new()));
            let seen = Arc::clone(&ranges);
            let served = AtomicUsize::new(0);
            std::thread::spawn(move || {
                for stream in listener.incoming() {
                    let Ok(stream) = stream else { continue };
                    let n = served.fetch_add(1, Ordering::SeqCst);
                    // A client hanging up mid-response is part of some tests, not a failure.
                    let _ = serve(stream, &body, mode, n, &seen);
                }
            });
            Self {
                url: format!("http://{addr}/{PTH_FILE_NAME}"),
                ranges,
            }
        }

        fn ranges(&self) -> Vec<Option<String>> {
            self.ranges.lock().expect("range log").clone()
        }
    }

    fn serve(
        stream: TcpStream,
        body: &[u8],
        mode: Mode,
        index: usize,
        seen: &Mutex<Vec<Option<String>>>,
    ) -> io::Result<()> {
        let mut reader = BufReader::new(stream.try_clone()?);
        let mut request_line = String::new();
        reader.read_line(&mut request_line)?;
        let mut range = None;
        loop {
            let mut line = String::new();
            if reader.read_line(&mut line)? == 0 || line.trim().is_empty() {
                break;
            }
            if let Some((name, value)) = line.split_once(':')
                && name.trim().eq_ignore_ascii_case("range")
            {
                range = Some(value.trim().to_owned());
            }
        }
        seen.lock().expect("range log").push(range.clone());
        let total = body.len();
        let mut out = stream;
        let head = |status: &str, extra: &str, length: usize| {
            format!(
                "HTTP/1.1 {status}\r\nContent-Length: {length}\r\n{extra}Connection: close\r\n\r\n"
            )
        };
        let ranged = matches!(mode, Mode::Ranges) || (mode == Mode::HalfThenRanges && index > 0);
        let start = range
            .as_deref()
            .and_then(|r| r.strip_prefix("bytes="))
            .and_then(|r| r.strip_suffix('-'))
            .and_then(|s| s.parse::<usize>().ok());
        match (mode, start) {
            (Mode::NotFound, _) => out.write_all(head("404 Not Found", "", 0).as_bytes())?,
            (_, Some(start)) if ranged && start >= total => {
                let extra = format!("Content-Range: bytes */{total}\r\n");
                out.write_all(head("416 Range Not Satisfiable", &extra, 0).as_bytes())?;
            }
            (_, Some(start)) if ranged => {
                let extra = format!("Content-Range: bytes {start}-{}/{total}\r\n", total - 1);
                out.write_all(head("206 Partial Content", &extra, total - start).as_bytes())?;
                out.write_all(&body[start..])?;
            }
            _ => {
                let sent = match mode {
                    Mode::HalfThenRanges => total / 2,
                    Mode::Short => total - 100,
                    _ => total,
                };
                out.write_all(head("200 OK", "", total).as_bytes())?;
                out.write_all(&body[..sent])?;
            }
        }
        out.flush()
    }

    fn options(server: &Server, dir: &Path) -> DownloadOptions {
        DownloadOptions {
            url: server.url.clone(),
            cache_dir: dir.to_path_buf(),
            file_name: PTH_FILE_NAME.to_owned(),
            expected_size: None,
            progress: false,
            keep_pth: false,
        }
    }

    /// A fresh, empty directory for one test.
    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("unicorrn-download-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("create the scratch directory");
        dir
    }

    /// Every tensor of `converted` equals the fixture's `weights.safetensors`, bit for bit.
    fn assert_same_tensors(converted: &Path) {
        let ours = SafetensorsFile::open(converted).expect("open the converted file");
        let reference = SafetensorsFile::open(fixture_dir().join("weights.safetensors"))
            .expect("open the fixture weights");
        let mut keys = ours.keys();
        let mut want = reference.keys();
        keys.sort();
        want.sort();
        assert_eq!(keys, want, "tensor names");
        assert!(!keys.is_empty(), "the fixture has tensors");
        for key in &keys {
            let (a, b) = (
                ours.raw(key).expect("our tensor"),
                reference.raw(key).expect("fixture tensor"),
            );
            assert_eq!(
                (a.dtype, a.shape),
                (b.dtype, b.shape),
                "type and shape of `{key}`"
            );
            assert!(a.bytes == b.bytes, "bytes of `{key}` differ");
        }
    }

    #[test]
    fn full_download_converts_to_the_fixture_weights() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::Ranges);
        let dir = scratch("full");
        let mut opts = options(&server, &dir);
        opts.keep_pth = true;
        opts.expected_size = Some(body.len() as u64);
        let report = download(&opts).expect("download");
        let total = body.len() as u64;
        assert_eq!(
            (report.downloaded, report.resumed_from, report.total),
            (total, 0, total)
        );
        assert!(!report.already_cached);
        assert_eq!(report.weights, dir.join(WEIGHTS_FILE_NAME));
        let pth = report.pth.clone().expect("kept .pth");
        assert!(
            fs::read(&pth).expect("read .pth") == body,
            "the .pth is the served file"
        );
        assert!(!part_path(&pth).exists(), "no .part left");
        assert_same_tensors(&report.weights);
        assert_eq!(cached_weights(&dir), Some(report.weights.clone()));
        assert_eq!(server.ranges(), vec![None], "one request, no range");

        // A second run finds the cache and makes no request.
        let again = download(&opts).expect("second download");
        assert!(again.already_cached && again.convert.is_none());
        assert_eq!(server.ranges().len(), 1);
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn interrupted_download_resumes_with_a_range() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::HalfThenRanges);
        let dir = scratch("resume");
        let opts = options(&server, &dir);
        let part = part_path(&dir.join(PTH_FILE_NAME));

        let err = download(&opts).expect_err("the first response stops half way");
        assert!(
            matches!(err, DownloadError::Interrupted { .. }),
            "got {err:?}"
        );
        assert!(err.to_string().contains("resume"), "message: {err}");
        let kept = fs::metadata(&part).expect("the .part stays").len();
        assert!(kept > 0 && kept < body.len() as u64, "kept {kept} bytes");
        assert!(!dir.join(PTH_FILE_NAME).exists() && cached_weights(&dir).is_none());
        assert!(missing_weights_hint(&dir).contains("partial download"));

        let report = download(&opts).expect("resumed download");
        assert_eq!(report.resumed_from, kept);
        assert_eq!(report.downloaded, body.len() as u64 - kept);
        assert_eq!(report.total, body.len() as u64);
        assert_eq!(server.ranges(), vec![None, Some(format!("bytes={kept}-"))]);
        assert!(!part.exists() && report.pth.is_none() && !dir.join(PTH_FILE_NAME).exists());
        assert_same_tensors(&report.weights);
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn server_ignoring_the_range_restarts_from_zero() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::IgnoresRange);
        let dir = scratch("norange");
        let mut opts = options(&server, &dir);
        opts.keep_pth = true;
        // A stale part whose bytes are wrong: appending to it would corrupt the file.
        let part = part_path(&dir.join(PTH_FILE_NAME));
        fs::write(&part, vec![0xAB; 1000]).expect("write a stale part");

        let report = download(&opts).expect("download");
        assert_eq!(server.ranges(), vec![Some("bytes=1000-".to_owned())]);
        assert_eq!(
            (report.resumed_from, report.downloaded),
            (0, body.len() as u64)
        );
        let pth = report.pth.clone().expect("kept .pth");
        assert!(
            fs::read(&pth).expect("read .pth") == body,
            "the .pth is the served file"
        );
        assert_same_tensors(&report.weights);
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn complete_part_is_verified_by_a_416() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::Ranges);
        let dir = scratch("complete");
        let opts = options(&server, &dir);
        fs::write(part_path(&dir.join(PTH_FILE_NAME)), &body).expect("write a complete part");

        let report = download(&opts).expect("download");
        let total = body.len() as u64;
        assert_eq!(server.ranges(), vec![Some(format!("bytes={total}-"))]);
        assert_eq!(
            (report.downloaded, report.resumed_from, report.total),
            (0, total, total)
        );
        assert_same_tensors(&report.weights);
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn not_found_names_the_url() {
        let server = Server::start(Vec::new(), Mode::NotFound);
        let dir = scratch("404");
        let err = download(&options(&server, &dir)).expect_err("404");
        match &err {
            DownloadError::Http { url, status } => {
                assert_eq!((url.as_str(), *status), (server.url.as_str(), 404));
            }
            other => panic!("expected an HTTP error, got {other:?}"),
        }
        assert!(err.to_string().contains(&server.url), "message: {err}");
        assert!(cached_weights(&dir).is_none());
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn wrong_expected_size_is_refused_without_a_final_file() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::Ranges);
        let dir = scratch("size");
        let mut opts = options(&server, &dir);
        let total = body.len() as u64;
        opts.expected_size = Some(total + 1);
        let err = download(&opts).expect_err("size mismatch");
        match err {
            DownloadError::SizeMismatch {
                expected, actual, ..
            } => assert_eq!((expected, actual), (total + 1, total)),
            other => panic!("expected SizeMismatch, got {other:?}"),
        }
        assert!(!dir.join(PTH_FILE_NAME).exists() && cached_weights(&dir).is_none());
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn short_body_is_an_error_not_a_truncated_file() {
        let body = fixture_checkpoint();
        let server = Server::start(body.clone(), Mode::Short);
        let dir = scratch("short");
        let err = download(&options(&server, &dir)).expect_err("short body");
        match &err {
            DownloadError::Interrupted { have, .. } => {
                assert!(*have < body.len() as u64, "have {have}");
            }
            other => panic!("expected Interrupted, got {other:?}"),
        }
        assert!(!dir.join(PTH_FILE_NAME).exists() && cached_weights(&dir).is_none());
        let part = fs::metadata(part_path(&dir.join(PTH_FILE_NAME))).expect("the .part stays");
        assert!(part.len() < body.len() as u64);
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn unconvertible_download_keeps_the_pth_and_no_weights() {
        let server = Server::start(b"not a torch checkpoint".to_vec(), Mode::Ranges);
        let dir = scratch("garbage");
        let err = download(&options(&server, &dir)).expect_err("not a .pth");
        assert!(matches!(err, DownloadError::Convert { .. }), "got {err:?}");
        assert!(err.to_string().contains("delete it"), "message: {err}");
        assert!(
            dir.join(PTH_FILE_NAME).is_file(),
            "the .pth stays for inspection"
        );
        assert!(cached_weights(&dir).is_none());
        let leftovers: Vec<_> = fs::read_dir(&dir)
            .expect("list the cache")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(
            leftovers,
            vec![OsString::from(PTH_FILE_NAME)],
            "no temporary file left"
        );
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn bad_file_names_are_refused() {
        let server = Server::start(Vec::new(), Mode::NotFound);
        let dir = scratch("name");
        for name in ["", "../escape.pth", "sub/dir.pth"] {
            let mut opts = options(&server, &dir);
            opts.file_name = name.to_owned();
            let err = download(&opts).expect_err("bad name");
            assert!(
                matches!(&err, DownloadError::BadFileName { name: n } if n == name),
                "{name:?}: {err:?}"
            );
        }
        assert!(server.ranges().is_empty(), "no request for a bad name");
        fs::remove_dir_all(&dir).expect("clean up");
    }

    /// An environment holding exactly `pairs`.
    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<OsString> + 'a {
        move |name| {
            pairs
                .iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| OsString::from(v))
        }
    }

    #[test]
    fn cache_dir_follows_the_environment_in_order() {
        const ALL: [(&str, &str); 3] = [
            (CACHE_DIR_ENV, "/c/own"),
            ("XDG_CACHE_HOME", "/c/xdg"),
            ("HOME", "/home/u"),
        ];
        let all = ALL;
        let got = |pairs: &[(&str, &str)]| cache_dir_from(env(pairs)).expect("a cache dir");
        assert_eq!(got(&all), PathBuf::from("/c/own"));
        assert_eq!(got(&all[1..]), PathBuf::from("/c/xdg/unicorrn"));
        assert_eq!(got(&all[2..]), PathBuf::from("/home/u/.cache/unicorrn"));
        assert_eq!(
            got(&[
                (CACHE_DIR_ENV, ""),
                ("XDG_CACHE_HOME", "rel"),
                ("HOME", "/h")
            ]),
            PathBuf::from("/h/.cache/unicorrn"),
            "empty and relative values are skipped"
        );
        let err = cache_dir_from(env(&[])).expect_err("nothing set");
        assert!(matches!(err, DownloadError::NoCacheDir));
        assert!(err.to_string().contains(CACHE_DIR_ENV));
    }

    #[test]
    fn hint_names_the_command_and_the_cache() {
        let dir = scratch("hint");
        let hint = missing_weights_hint(&dir);
        assert!(hint.contains("`unicorrn download`") && hint.contains("--weights"));
        assert!(hint.contains(&dir.display().to_string()));
        assert!(!hint.contains("partial"));
        assert_eq!(cached_weights(&dir), None);
        fs::write(dir.join(WEIGHTS_FILE_NAME), b"x").expect("write");
        assert_eq!(cached_weights(&dir), Some(dir.join(WEIGHTS_FILE_NAME)));
        fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn content_range_parsing() {
        assert_eq!(
            parse_content_range("bytes 10-99/100"),
            Some(ContentRange::Bytes {
                start: 10,
                end: 99,
                total: 100
            })
        );
        assert_eq!(
            parse_content_range("bytes */100"),
            Some(ContentRange::Unsatisfied { total: 100 })
        );
        for bad in [
            "bytes 10-99/*",
            "bytes 10-100/100",
            "bytes 9-3/100",
            "items 0-1/2",
            "",
        ] {
            assert_eq!(parse_content_range(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn bar_template_parses() {
        assert!(ProgressStyle::with_template(BAR_TEMPLATE).is_ok());
    }
}
