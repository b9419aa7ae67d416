//! Support code for the workspace's integration tests (`integration/`).
//!
//! * [`repo_root`]: where the workspace lives, so tests can find files by path.
//! * [`fuzz_entry`]: what each fuzz target does with one input, shared with the replay test.
//! * [`parity`]: the official fixtures, read by tensor name, and the parity table.
//! * [`crc32`]: the checksum of zip entries and PNG chunks, for tests that write them.
#![forbid(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "test support reads files; std is what it is for"
)]

pub mod fuzz_entry;
pub mod parity;

use std::path::PathBuf;

/// The workspace root (the directory holding the root `Cargo.toml`).
pub fn repo_root() -> PathBuf {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(PathBuf::from).unwrap_or(here)
}

pub use unicorrn_model::crc32;
