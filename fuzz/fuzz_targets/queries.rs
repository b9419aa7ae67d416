//! The command line's query-file reader on arbitrary bytes: `unicorrn_cli::inputs::read_queries`
//! (text tables or NPY, sniffed from the content) reads the bytes from a temporary file,
//! as `--queries FILE` does.
//!
//! The steps are `unicorrn_tests::fuzz_entry::queries`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::queries(data));
