//! The wire format's `validate_request` on arbitrary bytes: byte 0 is a control byte (bit 0:
//! the payload one byte off its 8-byte alignment), the next 184 the request header as
//! `PROTOCOL.md` lays it out, the rest the payload. A request that validates is read
//! through every accessor the server uses: queries (explicit and grid, on the network grid
//! too), the value rules and the response size.
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_fuzz::{HEADER_BYTES, request_header};
use unicorrn_protocol::{Limits, ValidRequest, validate_request};

fn exercise(valid: &ValidRequest<'_>, limits: &Limits) {
    assert!(valid.row_count <= limits.max_queries as usize);
    assert!(valid.response_floats() <= limits.max_response_floats());
    let mut q = [0f32; 3];
    let last = valid.row_count.saturating_sub(1);
    for i in [0, 1, valid.row_count / 2, last] {
        if i < valid.row_count {
            assert!(
                valid.query(i, &mut q).is_some(),
                "query {i} of {}",
                valid.row_count
            );
        }
    }
    assert!(valid.query(valid.row_count, &mut q).is_none());
    let _ = valid.check_queries();
    let _ = valid.check_values();
}

fuzz_target!(|data: &[u8]| {
    let Some((&control, rest)) = data.split_first() else {
        return;
    };
    let Some(head) = rest.get(..HEADER_BYTES) else {
        return;
    };
    let header = request_header(head.try_into().expect("HEADER_BYTES"));
    let body = &rest[HEADER_BYTES..];
    // An 8-byte aligned buffer, as iceoryx2's payloads are (64-aligned).
    let misalign = usize::from(control & 1);
    let mut words = vec![0u64; (body.len() + misalign).div_ceil(8)];
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
    bytes[misalign..misalign + body.len()].copy_from_slice(body);
    let payload = &bytes[misalign..misalign + body.len()];
    let limits = Limits::default();
    if let Ok(valid) = validate_request(&header, payload, &limits) {
        exercise(&valid, &limits);
        if let Ok(grid) = valid.on_network_grid((512, 384), &limits) {
            exercise(&grid, &limits);
        }
    }
});
