//! `unicorrn`: correspondences between images and point clouds from the command line.
//!
//! Exit codes: 0 success, 1 failure (the message says what failed), 2 usage error.

use std::process::ExitCode;

use clap::Parser;
use unicorrn_cli::args::Cli;

fn main() -> ExitCode {
    // clap prints its own usage errors and exits with code 2.
    let cli = Cli::parse();
    match unicorrn_cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
