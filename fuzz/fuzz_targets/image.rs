//! Our image-decoding wrapper on arbitrary bytes: `decode_image` (PNG/JPEG only, the pixel
//! limit read from the header before decoding, truncated files refused), then the fused
//! normalise-and-resize to a small network size.
//!
//! The steps are `unicorrn_tests::fuzz_entry::image`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| unicorrn_tests::fuzz_entry::image(data));
