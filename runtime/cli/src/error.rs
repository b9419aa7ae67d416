//! The command line's one error type: a message for the user and an exit code.

use std::fmt;

/// A command failed (exit code 1) or was called wrongly (exit code 2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CliError {
    /// What to tell the user.
    pub message: String,
    /// `true` for a usage error (exit code 2), as clap reports its own.
    pub usage: bool,
}

impl CliError {
    /// A failure (exit code 1).
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            usage: false,
        }
    }

    /// A usage error (exit code 2).
    pub fn usage(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            usage: true,
        }
    }

    /// The process exit code: 1 for a failure, 2 for a usage error.
    pub fn exit_code(&self) -> u8 {
        if self.usage { 2 } else { 1 }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for CliError {}
