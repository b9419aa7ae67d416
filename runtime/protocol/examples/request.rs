//! Building a request as a client does and validating it as the server does, without any
//! shared memory: the header and payload are ordinary buffers here. An image → point-cloud
//! (`img2pcd`) request with two explicit pixel queries.
//!
//! Run with `cargo run -p unicorrn-protocol --example request`.

use core::ops::Range;

use unicorrn_protocol::{
    Limits, Queries, QueryShape, RequestHeader, Section, Side, SideShape, ValidRequest, Violation,
    layout_request, validate_request,
};

fn main() -> Result<(), Violation> {
    // The client's half: shapes in, header and payload length out.
    let layout = layout_request(
        1,
        SideShape::Image {
            width: 4,
            height: 3,
        },
        SideShape::Cloud { points: 5 },
        QueryShape::Explicit { count: 2 },
    )?;
    let mut header = layout.header;
    header.deadline_ms = 500;
    println!("payload of {} bytes:", layout.payload_len);
    for (name, s) in [
        ("source image", header.source_image),
        ("target points", header.target_points),
        ("queries", header.queries),
    ] {
        println!("  {name:>13}: offset {:>3}, {:>3} bytes", s.offset, s.len);
    }
    let words = write_payload(&header, layout.payload_len, &[0.5, 0.5, 3.5, 2.5]);
    let payload = &bytemuck::cast_slice(&words)[..layout.payload_len];

    // The server's half: structural checks on the header only, then borrowed sections.
    let limits = Limits::default();
    let request = validate_request(&header, payload, &limits)?;
    request.check_values()?; // finite points, queries inside the image
    describe(&request);

    // A query outside the 4 × 3 image is refused with a code, a field and the value.
    let bad_words = write_payload(&header, layout.payload_len, &[0.5, 0.5, 9.0, 2.5]);
    let bad_payload = &bytemuck::cast_slice(&bad_words)[..layout.payload_len];
    let refused = validate_request(&header, bad_payload, &limits)?.check_values();
    println!(
        "query x = 9 in a 4-pixel-wide image: {}",
        refused.expect_err("outside")
    );

    // So is a request past the server's limits, before any byte of the payload is read.
    let mut tight = Limits::default();
    tight.max_points = 4;
    let refused = validate_request(&header, payload, &tight).expect_err("5 points > 4");
    println!("5 points at a server that takes 4:   {refused}");
    Ok(())
}

/// The client writes its data straight into the payload. iceoryx2 hands out 8-byte
/// aligned payloads; a `Vec<u64>` stands in for one here.
fn write_payload(header: &RequestHeader, len: usize, queries: &[f32]) -> Vec<u64> {
    let mut words = vec![0u64; len.div_ceil(8)];
    let payload: &mut [u8] = &mut bytemuck::cast_slice_mut(&mut words)[..len];
    for (i, b) in payload[range(header.source_image)].iter_mut().enumerate() {
        *b = (i * 20) as u8; // RGB8, row-major, no padding
    }
    let cloud: &mut [f32] = bytemuck::cast_slice_mut(&mut payload[range(header.target_points)]);
    for (i, v) in cloud.iter_mut().enumerate() {
        *v = i as f32 * 0.1; // x, y, z per point
    }
    let q: &mut [f32] = bytemuck::cast_slice_mut(&mut payload[range(header.queries)]);
    q.copy_from_slice(queries); // pixels (x, y)
    words
}

fn range(s: Section) -> Range<usize> {
    s.offset as usize..(s.offset + s.len) as usize
}

fn describe(request: &ValidRequest<'_>) {
    println!(
        "valid {} request {}: {} rows of {} floats in the response, deadline {} ms",
        request.direction.name(),
        request.request_id,
        request.row_count,
        request.direction.row_floats(),
        request.deadline_ms
    );
    if let Side::Image(image) = request.source {
        println!(
            "  source: {}×{} RGB8, first pixel {:?}",
            image.width,
            image.height,
            &image.rgb[..3]
        );
    }
    if let Side::Cloud(points) = request.target {
        println!(
            "  target: {} points, the last {:?}",
            points.len() / 3,
            &points[points.len() - 3..]
        );
    }
    if let Queries::Explicit(q) = request.queries {
        println!("  queries: {q:?}");
    }
}
