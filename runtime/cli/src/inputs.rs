//! Reading the user's files: images, point clouds and query lists, each error naming the
//! file.

use std::path::Path;

use unicorrn_model::{
    MAX_IMAGE_FILE_BYTES, MAX_TABLE_FILE_BYTES, RgbImage, decode_image, parse_npy,
    read_file_sniffed,
};
use unicorrn_pipeline::Queries2d;

use crate::CliError;

/// The whole file, refused by name when it is a directory, longer than `limit`, or when
/// its first bytes fail `check` (before the rest is read).
fn read(
    path: &Path,
    what: &'static str,
    limit: u64,
    check: &dyn Fn(&[u8]) -> Result<(), String>,
) -> Result<Vec<u8>, CliError> {
    read_file_sniffed(path, what, limit, check).map_err(|e| CliError::new(e.to_string()))
}

/// A PNG or JPEG signature.
fn image_signature(first: &[u8]) -> Result<(), String> {
    if first.starts_with(b"\x89PNG\r\n\x1a\n") || first.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Ok(())
    } else {
        Err(format!(
            "cannot decode it: not a PNG or JPEG file (it starts with {:02x?})",
            &first[..first.len().min(8)]
        ))
    }
}

/// NPY, or text (no NUL byte among the first bytes).
fn table_signature(first: &[u8]) -> Result<(), String> {
    if first.starts_with(b"\x93NUMPY") || !first.contains(&0) {
        Ok(())
    } else {
        Err(format!(
            "neither NPY nor text (it starts with {:02x?})",
            &first[..first.len().min(8)]
        ))
    }
}

/// Decodes a PNG or JPEG file to RGB8.
///
/// # Errors
/// [`CliError`] naming the file when it is missing or not a readable image.
pub fn read_image(path: &Path) -> Result<RgbImage, CliError> {
    let bytes = read(path, "image", MAX_IMAGE_FILE_BYTES, &image_signature)?;
    decode_image(&bytes).map_err(|e| CliError::new(format!("image {}: {e}", path.display())))
}

/// Reads a point cloud (`.ply`, `.pcd`, `.npy`, `.xyz`/`.txt`) as f32 points.
///
/// # Errors
/// [`CliError`] naming the file and the problem.
pub fn read_cloud(path: &Path) -> Result<Vec<[f32; 3]>, CliError> {
    let points = unicorrn_model::read_cloud_file(path)
        .map_err(|e| CliError::new(format!("point cloud {}: {e}", path.display())))?;
    Ok(points.iter().map(|p| p.map(|v| v as f32)).collect())
}

/// A query file: one query per row, `x,y` (pixels) or `x,y,z` (points), comma- or
/// space-separated text with an optional header line, or an NPY array `(N, d)` /
/// `(1, N, d)`. Integer text or an integer NPY dtype gives integer pixel queries (the
/// official README's kind); anything else sub-pixel ones.
pub enum QueryFile {
    /// Two columns.
    Pixels(Queries2d),
    /// Three columns.
    Points(Vec<[f32; 3]>),
}

/// Reads a query file (see [`QueryFile`]).
///
/// # Errors
/// [`CliError`] naming the file, and the row for a malformed one.
pub fn read_queries(path: &Path) -> Result<QueryFile, CliError> {
    let bytes = read(path, "query file", MAX_TABLE_FILE_BYTES, &table_signature)?;
    let named = |problem: String| CliError::new(format!("queries {}: {problem}", path.display()));
    let (rows, cols, integer) = if bytes.starts_with(b"\x93NUMPY") {
        npy_table(&bytes).map_err(named)?
    } else {
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            named(format!(
                "neither NPY nor UTF-8 text (byte {} is not part of a UTF-8 character)",
                e.valid_up_to()
            ))
        })?;
        text_table(text).map_err(named)?
    };
    match cols {
        2 if integer => {
            let q = rows
                .chunks_exact(2)
                .enumerate()
                .map(|(i, r)| {
                    let conv = |v: f64| {
                        (v.abs() < 2.0e9).then_some(v as i32).ok_or_else(|| {
                            named(format!("row {i}: {v} does not fit a pixel index"))
                        })
                    };
                    Ok([conv(r[0])?, conv(r[1])?])
                })
                .collect::<Result<Vec<_>, CliError>>()?;
            Ok(QueryFile::Pixels(Queries2d::Integer(q)))
        }
        2 => Ok(QueryFile::Pixels(Queries2d::Subpixel(
            rows.chunks_exact(2).map(|r| [r[0], r[1]]).collect(),
        ))),
        3 => Ok(QueryFile::Points(
            rows.chunks_exact(3)
                .map(|r| [r[0] as f32, r[1] as f32, r[2] as f32])
                .collect(),
        )),
        c => Err(named(format!(
            "rows of {c} values; expected x,y (pixels) or x,y,z (points)"
        ))),
    }
}

/// Values row-major, the column count, and whether every value was written as an integer.
fn text_table(text: &str) -> Result<(Vec<f64>, usize, bool), String> {
    let mut values = Vec::new();
    let mut cols = None;
    let mut integer = true;
    let mut seen_content = false;
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        // Only the first line with content may be a header: a file whose every line fails
        // to parse (a `;`-separated one) must name its first data line, not read as empty.
        let may_be_header = !seen_content;
        seen_content = true;
        let Ok(row) = parsed else {
            if may_be_header {
                continue; // a header line
            }
            return Err(format!(
                "line {}: not numbers: `{line}`{}",
                n + 1,
                separator_hint(line)
            ));
        };
        match cols {
            None => cols = Some(row.len()),
            Some(c) if c != row.len() => {
                return Err(format!(
                    "line {}: {} values where earlier rows have {c}",
                    n + 1,
                    row.len()
                ));
            }
            _ => {}
        }
        integer &= fields.iter().all(|f| f.parse::<i64>().is_ok());
        values.extend(row);
    }
    let cols = cols.ok_or("no query rows")?;
    Ok((values, cols, integer))
}

/// A hint for a line that does not parse because of its separator (`;`, `|`, tabs are fine).
pub(crate) fn separator_hint(line: &str) -> &'static str {
    if line.contains(';') {
        " (fields are separated by `,` or spaces; this line uses `;`)"
    } else if line.contains('|') {
        " (fields are separated by `,` or spaces; this line uses `|`)"
    } else {
        ""
    }
}

/// A little-endian NPY `(N, d)` or `(1, N, d)` of f4/f8/i4/i8, read by the model crate's
/// NPY reader (the one the point clouds use).
fn npy_table(bytes: &[u8]) -> Result<(Vec<f64>, usize, bool), String> {
    // The reader's errors say "npy: …" themselves.
    let array = parse_npy(bytes).map_err(|e| e.to_string())?;
    let cols = match array.shape[..] {
        [_, d] | [1, _, d] => d,
        ref other => {
            return Err(format!(
                "npy: shape {other:?}: expected (N, d) or (1, N, d)"
            ));
        }
    };
    Ok((array.values_f64(), cols, array.dtype.is_integer()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_tables_detect_integers_headers_and_ragged_rows() {
        let (v, c, int) = text_table("x,y\n1,2\n3 4\n").unwrap();
        assert_eq!((v, c, int), (vec![1.0, 2.0, 3.0, 4.0], 2, true));
        let (_, c, int) = text_table("1.5,2\n").unwrap();
        assert_eq!((c, int), (2, false));
        assert!(text_table("1,2\n3\n").unwrap_err().contains("line 2"));
        assert!(text_table("1,2\nx,y\n").unwrap_err().contains("line 2"));
        assert!(text_table("").is_err());
    }

    #[test]
    fn npy_tables_read_shapes_and_dtypes() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let header = "{'descr': '<i4', 'fortran_order': False, 'shape': (1, 2, 2), }";
        let mut h = header.to_owned();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        b.extend((h.len() as u16).to_le_bytes());
        b.extend(h.as_bytes());
        for v in [1i32, 2, 3, 4] {
            b.extend(v.to_le_bytes());
        }
        assert_eq!(npy_table(&b).unwrap(), (vec![1.0, 2.0, 3.0, 4.0], 2, true));
        b.pop();
        assert!(npy_table(&b).unwrap_err().contains("bytes"));
        // The preamble alone: truncated, not a panic.
        let e = npy_table(b"\x93NUMPY\x01").unwrap_err();
        assert!(e.contains("truncated at byte 7"), "{e}");
    }

    #[test]
    fn a_semicolon_separated_line_is_named() {
        let e = text_table("1;2\n3;4\n").unwrap_err();
        assert!(e.contains("line 2") && e.contains("`;`"), "{e}");
    }
}
