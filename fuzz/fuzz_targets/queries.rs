//! The command line's query-file reader on arbitrary bytes: `unicorrn_cli::inputs::read_queries`
//! (text tables or NPY, sniffed from the content) reads the bytes from a temporary file,
//! as `--queries FILE` does.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use unicorrn_cli::inputs::{QueryFile, read_queries};

fn scratch() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        // /dev/shm where there is one: no disk traffic per execution.
        let shm = PathBuf::from("/dev/shm");
        let dir = if shm.is_dir() {
            shm
        } else {
            std::env::temp_dir()
        };
        dir.join(format!("unicorrn-fuzz-queries-{}", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    let path = scratch();
    std::fs::write(path, data).expect("the scratch file is writable");
    match read_queries(path) {
        Ok(QueryFile::Pixels(q)) => {
            let _ = q;
        }
        Ok(QueryFile::Points(p)) => {
            let _ = p.len();
        }
        Err(_) => {}
    }
});
