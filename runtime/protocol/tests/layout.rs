//! `PROTOCOL.md` is the contract for non-Rust clients: every offset, size and code it lists
//! must be what the Rust types really are.

use core::mem::{align_of, offset_of, size_of};
use unicorrn_protocol::{ErrorCode, Field, RequestHeader, ResponseHeader, Section};

const DOC: &str = include_str!("../PROTOCOL.md");

/// The rows `| offset | size | type | field | … |` of the table under `heading`.
fn table(heading: &str) -> Vec<(usize, usize, String)> {
    let start = DOC
        .find(heading)
        .unwrap_or_else(|| panic!("no heading {heading:?}"));
    DOC[start..]
        .lines()
        .skip(1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|line| {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            let number = |i: usize| -> usize {
                cells[i]
                    .parse()
                    .unwrap_or_else(|_| panic!("bad number in {line:?}"))
            };
            (number(1), number(2), cells[4].trim_matches('`').to_owned())
        })
        .collect()
}

macro_rules! offsets {
    ($ty:ty, [$($field:ident),* $(,)?]) => {
        vec![$((stringify!($field).to_owned(), offset_of!($ty, $field))),*]
    };
}

fn check(heading: &str, size: usize, fields: Vec<(String, usize)>) {
    let rows = table(heading);
    assert_eq!(rows.len(), fields.len(), "{heading}: one row per field");
    for ((offset, len, name), (field, real)) in rows.iter().zip(&fields) {
        assert_eq!(name, field, "{heading}: fields in order");
        assert_eq!(*offset, *real, "{heading}: offset of {field}");
        let end = fields
            .iter()
            .map(|(_, o)| *o)
            .filter(|o| o > real)
            .min()
            .unwrap_or(size);
        assert_eq!(
            *len,
            end - real,
            "{heading}: size of {field} (no padding after it)"
        );
    }
    let documented: usize = heading
        .split('(')
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no size in heading {heading:?}"));
    assert_eq!(documented, size, "{heading}: total size");
}

#[test]
fn request_header_matches_the_document() {
    assert_eq!(align_of::<RequestHeader>(), 8);
    check(
        "## Request header (184 bytes",
        size_of::<RequestHeader>(),
        offsets!(
            RequestHeader,
            [
                magic,
                version,
                request_id,
                direction,
                query_mode,
                flags,
                grid_step,
                source_width,
                source_height,
                source_format,
                target_width,
                target_height,
                target_format,
                source_point_count,
                target_point_count,
                query_count,
                deadline_ms,
                cycle_radius,
                voxel_size,
                seed,
                client_listener_lo,
                client_listener_hi,
                source_image,
                target_image,
                source_points,
                target_points,
                queries,
            ]
        ),
    );
}

#[test]
fn section_matches_the_document() {
    assert_eq!(align_of::<Section>(), 8);
    check(
        "## Section (16 bytes",
        size_of::<Section>(),
        offsets!(Section, [offset, len]),
    );
}

#[test]
fn response_header_matches_the_document() {
    assert_eq!(align_of::<ResponseHeader>(), 8);
    check(
        "## Response header (72 bytes",
        size_of::<ResponseHeader>(),
        offsets!(
            ResponseHeader,
            [
                magic,
                version,
                request_id,
                status,
                error_code,
                error_detail,
                error_field,
                direction,
                row_count,
                source_dims,
                target_dims,
                row_floats,
                queue_us,
                compute_us,
            ]
        ),
    );
}

#[test]
fn every_error_code_is_documented_with_its_number_and_name() {
    for code in ErrorCode::ALL {
        let row = format!("| {} | `{}` |", code as u32, code.name());
        assert!(DOC.contains(&row), "PROTOCOL.md lacks the row {row:?}");
        assert_eq!(ErrorCode::from_u32(code as u32), Some(code));
    }
    assert_eq!(ErrorCode::from_u32(0), None);
    assert_eq!(ErrorCode::from_u32(ErrorCode::ALL.len() as u32 + 1), None);
}

#[test]
fn every_field_is_documented_with_its_number() {
    for field in Field::ALL {
        let entry = format!("{} {}", field as u32, field.name().replace('_', " "));
        assert!(
            DOC.contains(&entry),
            "PROTOCOL.md lacks the field {entry:?}"
        );
        assert_eq!(Field::from_u32(field as u32), Some(field));
    }
}
