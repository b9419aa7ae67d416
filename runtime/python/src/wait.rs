//! Running a forward off the GIL, interruptibly: the job runs on a worker thread while the
//! calling thread waits without the GIL, waking every 50 ms to let Python handle signals
//! (Ctrl-C raises `KeyboardInterrupt` at once; the abandoned job finishes in the background
//! and its answer is dropped).

use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use pyo3::prelude::*;

use crate::errors::runtime_error;

/// How often a waiting call checks for signals.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs `job` on a new thread and waits for it with the GIL released, checking Python's
/// signal handlers every [`SIGNAL_POLL`].
///
/// # Errors
/// `KeyboardInterrupt` (or whatever a signal handler raises); `RuntimeError` when the
/// thread cannot start or the job panicked.
pub(crate) fn interruptible<T, F>(py: Python<'_>, job: F) -> PyResult<T>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    let (send, mut receive) = mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("unicorrn-forward".to_owned())
        .spawn(move || {
            // The receiver is gone when the caller was interrupted: nobody wants the answer.
            let _ = send.send(job());
        })
        .map_err(|e| runtime_error(format!("cannot start a worker thread: {e}")))?;
    loop {
        // The receiver travels into the GIL-free closure and back (it is `Send`, not `Sync`).
        let (back, answer) = py.detach(move || {
            let answer = receive.recv_timeout(SIGNAL_POLL);
            (receive, answer)
        });
        receive = back;
        match answer {
            Ok(answer) => return Ok(answer),
            Err(RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(RecvTimeoutError::Disconnected) => {
                return Err(runtime_error(
                    "the worker thread stopped without an answer (a bug: it panicked)",
                ));
            }
        }
    }
}
