//! The PCD reader (ASCII and binary) on arbitrary bytes: `read_pcd`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = unicorrn_model::read_pcd(data);
});
