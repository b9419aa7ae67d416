//! Progress on stderr: a spinner that appears only when a step takes longer than a second,
//! and nothing at all under `--quiet` or when stderr is not a terminal.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How much the command says on stderr.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verbosity {
    /// Progress and one summary line per step.
    Normal,
    /// Errors only.
    Quiet,
}

/// One running step (loading, a forward pass). Finish it with [`Step::done`].
pub struct Step {
    bar: ProgressBar,
    finished: Arc<AtomicBool>,
    started: Instant,
    message: String,
    verbosity: Verbosity,
}

impl Step {
    /// Starts `message`; the spinner shows after one second if the step is still running.
    pub fn start(message: impl Into<String>, verbosity: Verbosity) -> Self {
        let message = message.into();
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template("{spinner} {msg} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.set_message(message.clone());
        let finished = Arc::new(AtomicBool::new(false));
        if verbosity == Verbosity::Normal && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            let (bar, finished) = (bar.clone(), finished.clone());
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_secs(1));
                if !finished.load(Ordering::Acquire) {
                    bar.set_draw_target(ProgressDrawTarget::stderr());
                    bar.enable_steady_tick(Duration::from_millis(120));
                }
            });
        }
        Self {
            bar,
            finished,
            started: Instant::now(),
            message,
            verbosity,
        }
    }

    /// Ends the step and, unless quiet, prints `message (seconds)` on stderr.
    pub fn done(self) -> Duration {
        self.finished.store(true, Ordering::Release);
        self.bar.finish_and_clear();
        let elapsed = self.started.elapsed();
        if self.verbosity == Verbosity::Normal {
            eprintln!("{} ({:.2} s)", self.message, elapsed.as_secs_f64());
        }
        elapsed
    }
}

/// Runs `f` as one step.
pub fn step<T>(
    message: impl Into<String>,
    verbosity: Verbosity,
    f: impl FnOnce() -> T,
) -> (T, Duration) {
    let s = Step::start(message, verbosity);
    let out = f();
    (out, s.done())
}
