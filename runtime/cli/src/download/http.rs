//! The resumable HTTP fetch of `unicorrn download`: `GET` with `Range` from the `.part`'s
//! end, what each status means for the `.part` (200, 206, 416), the body streamed to disk
//! under a progress bar, and the sizes checked at the end.

use std::fs::{File, OpenOptions};
use std::io::{self, IsTerminal as _, Read as _, Write as _};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

use super::{DownloadError, DownloadOptions, Fetched, check_expected, file_size, io_error, remove};

/// A stalled connection fails after this long without a byte, keeping the `.part` to resume.
const READ_TIMEOUT: Duration = Duration::from_secs(60);

/// Connecting (DNS, TCP, TLS) gives up after this long.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// Bytes read from the socket per write to the `.part` file.
const CHUNK: usize = 1 << 20;

/// The progress bar: bytes so far, total, rate and time left.
pub(super) const BAR_TEMPLATE: &str =
    "{wide_bar} {bytes}/{total_bytes} {bytes_per_sec} ETA {eta} {msg}";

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
pub(super) fn fetch(opts: &DownloadOptions, part: &Path) -> Result<Fetched, DownloadError> {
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
        206 if have > 0 => Ok(partial(content_range.as_deref(), have)),
        206 => Err(DownloadError::BadResponse {
            url: url.to_owned(),
            problem: "HTTP 206 (partial content) to a request without a range".into(),
        }),
        416 if have > 0 => unsatisfied(opts, part, content_range.as_deref(), have),
        _ => Err(DownloadError::Http {
            url: url.to_owned(),
            status,
        }),
    }
}

/// A 206 to a request from `have`: the body when it is the rest of the file, from `have`
/// to the end; anything else starts again from nothing.
fn partial(content_range: Option<&str>, have: u64) -> Answer {
    match content_range.and_then(parse_content_range) {
        Some(ContentRange::Bytes { start, end, total })
            if start == have && end.checked_add(1) == Some(total) =>
        {
            Answer::Body(Plan {
                start,
                total: Some(total),
            })
        }
        _ => Answer::Restart,
    }
}

/// A 416 to a request from `have`: nothing lies past it, so the `.part` is complete when
/// its size is the file's (the header's total, else `expected_size`); else start again.
fn unsatisfied(
    opts: &DownloadOptions,
    part: &Path,
    content_range: Option<&str>,
    have: u64,
) -> Result<Answer, DownloadError> {
    let total = match content_range.and_then(parse_content_range) {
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
pub(super) enum ContentRange {
    /// `bytes start-end/total` (end inclusive); an unknown total (`*`) is not accepted.
    Bytes { start: u64, end: u64, total: u64 },
    /// `bytes */total`, sent with 416.
    Unsatisfied { total: u64 },
}

/// Parses `bytes a-b/n` or `bytes */n`; anything else is `None`.
pub(super) fn parse_content_range(value: &str) -> Option<ContentRange> {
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
pub(super) fn progress_bar(enabled: bool, total: Option<u64>, position: u64) -> ProgressBar {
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
