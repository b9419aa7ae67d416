//! The `unicorrn` command line as a library: the binary parses the arguments and calls
//! [`run()`]; the tests call the same functions.
//!
//! * [`args`]: the grammar (clap derive) — `match`, `match-pairs`, `locate`, `register`,
//!   `solve`, `convert`, `download`, `info`, `parity`, `serve`, `request`, `bench`.
//! * [`pairs`]: `match-pairs`, many image pairs for structure from motion (COLMAP
//!   database, hloc h5 files, JSON lines).
//! * [`run`](mod@run): the commands; [`model`]: which config and weights; [`inputs`]:
//!   images, clouds and query files; [`progress`]: spinners on stderr.
//! * Results: [`report`] (the JSON document, poses), [`output`] (the columns of JSON / CSV /
//!   NPY match tables; the formats are `unicorrn_model`'s), [`viz`] (PNG pictures and
//!   coloured PLY, drawn by the private `raster` module: lines, dots, blending).
//! * [`convert`](mod@convert) (the official checkpoint to safetensors, OUT replaced only
//!   when it is a regular file), [`download`] (the released checkpoint, resumable),
//!   [`parity`] (fixture directories), [`solve`] (poses from correspondence files),
//!   [`serve`](mod@serve) (the shared-memory server and its command-line client),
//!   [`bench`](mod@bench) (the LARGE model's timing on this machine).
//! * [`CliError`]: the message and the exit code (1 failure, 2 usage).
#![deny(unsafe_code)]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a runtime crate: files, processes and the network are what it is for"
)]

pub mod args;
pub mod bench;
mod bench_pairs;
pub mod convert;
pub mod download;
mod error;
pub mod inputs;
pub mod model;
pub mod output;
pub mod pairs;
pub mod parity;
pub mod progress;
mod raster;
pub mod report;
pub mod run;
pub mod serve;
pub mod solve;
pub mod viz;

pub use error::CliError;
pub use run::run;
