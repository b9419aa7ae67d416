//! A model-free handler whose answer is a pure function of the whole request, so the fault
//! tests, the Python test and the benchmarks can check every row a client gets back (and that
//! it got *its own* answer) without loading a model.
//!
//! Row `i` (query `q`, `s` = source dims): match coordinate `j` is `q[j mod s] + j + 1`, and the
//! confidence is [`confidence`] of the two sides' byte digests.
//!
//! Like the model handler, it checks the protocol's value rules where it reads the data: the
//! points in the pass that digests them, the queries before it answers.

use unicorrn_protocol::{ErrorCode, Field, Side, ValidRequest, Violation};

/// Wrapping sum of the bytes, modulo 2^32: cheap, and changes with any byte.
pub fn digest(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .fold(0u32, |sum, &b| sum.wrapping_add(u32::from(b)))
}

/// The digest of one validated side (its image bytes, or its points' bytes).
pub fn side_digest(side: &Side<'_>) -> u32 {
    match side {
        Side::Image(image) => digest(image.rgb),
        Side::Cloud(points) => digest(bytemuck::cast_slice(points)),
    }
}

/// The confidence the echo handler reports for these two digests (exact in `f32`).
pub fn confidence(source_digest: u32, target_digest: u32) -> f32 {
    let mixed = u64::from(source_digest) * 31 + u64::from(target_digest);
    // Below 2^20: exactly representable.
    (mixed % (1 << 20)) as f32
}

/// Writes the echo answer for `query` into `out` (`target_dims` match floats, then the
/// confidence).
pub fn answer_row(query: &[f32], confidence_value: f32, out: &mut [f32]) {
    let Some((conf, matched)) = out.split_last_mut() else {
        return;
    };
    for (j, m) in matched.iter_mut().enumerate() {
        *m = query[j % query.len()] + (j + 1) as f32;
    }
    *conf = confidence_value;
}

/// [`side_digest`] and the finite-points rule in one pass over the side.
///
/// # Errors
/// [`ErrorCode::NonFinitePoint`] in `field` with the index of the first NaN or infinite float.
pub fn checked_side_digest(side: &Side<'_>, field: Field) -> Result<u32, Violation> {
    let Side::Cloud(points) = side else {
        return Ok(side_digest(side));
    };
    let mut sum = 0u32;
    for (i, v) in points.iter().enumerate() {
        if !v.is_finite() {
            return Err(Violation::new(ErrorCode::NonFinitePoint, field, i));
        }
        sum = sum.wrapping_add(digest(&v.to_ne_bytes()));
    }
    Ok(sum)
}

/// The echo handler: checks the points as it digests them and the queries, then fills every
/// row's match and confidence (the server wrote the queries).
///
/// # Errors
/// The first value rule the request breaks (non-finite point, non-finite query, query outside
/// the image), with the code, field and detail validation used to report.
pub fn handle(request: &ValidRequest<'_>, rows: &mut [f32]) -> Result<(), Violation> {
    let source = checked_side_digest(&request.source, Field::SourcePoints)?;
    let target = checked_side_digest(&request.target, Field::TargetPoints)?;
    request.check_queries()?;
    let conf = confidence(source, target);
    let dims = request.direction.source_dims();
    for row in rows.chunks_exact_mut(request.direction.row_floats()) {
        let (query, rest) = row.split_at_mut(dims);
        answer_row(query, conf, rest);
    }
    Ok(())
}
