//! The downloader against a local HTTP server that serves the tiny fixture checkpoint.

use std::ffi::OsString;
use std::io::{BufRead as _, BufReader, Write as _};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use indicatif::ProgressStyle;
use unicorrn_model::SafetensorsFile;
use unicorrn_model::WeightSource as _;

use super::http::{BAR_TEMPLATE, ContentRange, parse_content_range};
use super::*;
use unicorrn_model::cache::cache_dir_from;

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
        format!("HTTP/1.1 {status}\r\nContent-Length: {length}\r\n{extra}Connection: close\r\n\r\n")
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
    let dir = std::env::temp_dir().join(format!("unicorrn-download-{name}-{}", std::process::id()));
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
    assert!(err.to_string().contains(CACHE_DIR_ENV));
    assert_eq!(DownloadError::NoCacheDir.to_string(), err.to_string());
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
