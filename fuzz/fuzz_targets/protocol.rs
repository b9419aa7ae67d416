//! The wire format's `validate_request` on arbitrary bytes: byte 0 is a control byte (bit 0:
//! the payload one byte off its 8-byte alignment), the next 184 the request header as
//! `PROTOCOL.md` lays it out, the rest the payload. A request that validates is read
//! through every accessor the server uses: queries (explicit and grid, on the network grid
//! too), the value rules and the response size.
//!
//! The steps are `unicorrn_tests::fuzz_entry::protocol`, which the regression test replays too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = unicorrn_tests::fuzz_entry::protocol(data);
});
