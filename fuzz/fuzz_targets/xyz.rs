//! The XYZ text reader on arbitrary text: `read_xyz`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = unicorrn_model::read_xyz(&text);
});
