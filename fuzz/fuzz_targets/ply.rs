//! The PLY reader (ASCII, binary little- and big-endian) on arbitrary bytes: `read_ply`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = unicorrn_model::read_ply(data);
});
