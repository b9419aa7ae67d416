//! `unicorrn parity DIR`: every direction file of a fixture directory made with the official
//! PyTorch code, run in reference mode and compared tensor by tensor
//! ([`unicorrn_model::parity`], the harness the workspace's tests use too).

use std::path::Path;

use unicorrn_model::parity::{Checker, FixtureDir, ParityError, ParityTable, TOLERANCE};

use crate::CliError;
use crate::progress::{Verbosity, step};

fn cli_error(e: ParityError) -> CliError {
    CliError::new(e.to_string())
}

/// Every direction file of `dir` against the model built from the config each names.
///
/// # Errors
/// [`CliError`] for an unreadable directory, config or weights, or a file that cannot run.
pub fn check_dir(dir: &Path, verbosity: Verbosity) -> Result<ParityTable, CliError> {
    let fixtures = FixtureDir::open(dir).map_err(cli_error)?;
    let mut checker = Checker::new(&fixtures);
    let mut table = ParityTable::new();
    for name in fixtures.directions().map_err(cli_error)? {
        let (rows, _) = step(name.clone(), verbosity, || {
            let fixture = fixtures.direction(&name)?.ok_or_else(|| ParityError::Io {
                path: dir.join(format!("{name}.safetensors")),
                problem: "vanished while the directory was read".into(),
            })?;
            checker.check(&fixture)
        });
        table.extend(rows.map_err(cli_error)?);
    }
    Ok(table)
}

/// `unicorrn parity DIR`: prints the table; exit code 1 when any tensor is out of
/// tolerance.
///
/// # Errors
/// As [`check_dir`], and a failure listing the tensors out of tolerance.
pub fn run(dir: &Path, verbosity: Verbosity) -> Result<(), CliError> {
    let table = check_dir(dir, verbosity)?;
    print!("{}", table.render());
    let failed = table.failed();
    println!(
        "{} tensors compared, {} outside {TOLERANCE:e}",
        table.rows().len(),
        failed.len()
    );
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::new(format!(
            "parity failed for {}",
            failed.join(", ")
        )))
    }
}
