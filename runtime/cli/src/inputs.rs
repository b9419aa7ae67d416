//! Reading the user's files: images, point clouds and query lists, each error naming the
//! file.

use std::path::Path;

use unicorrn_model::{RgbImage, decode_image};
use unicorrn_pipeline::Queries2d;

use crate::CliError;

fn read(path: &Path, what: &str) -> Result<Vec<u8>, CliError> {
    std::fs::read(path)
        .map_err(|e| CliError::new(format!("cannot read the {what} {}: {e}", path.display())))
}

/// Decodes a PNG or JPEG file to RGB8.
///
/// # Errors
/// [`CliError`] naming the file when it is missing or not a readable image.
pub fn read_image(path: &Path) -> Result<RgbImage, CliError> {
    let bytes = read(path, "image")?;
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
    let bytes = read(path, "query file")?;
    let named = |problem: String| CliError::new(format!("queries {}: {problem}", path.display()));
    let (rows, cols, integer) = if bytes.starts_with(b"\x93NUMPY") {
        npy_table(&bytes).map_err(named)?
    } else {
        let text =
            std::str::from_utf8(&bytes).map_err(|_| named("not UTF-8 text or NPY".into()))?;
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
        let Ok(row) = parsed else {
            if values.is_empty() && cols.is_none() {
                continue; // a header line
            }
            return Err(format!("line {}: not numbers: `{line}`", n + 1));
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

/// A little-endian NPY `(N, d)` or `(1, N, d)` of f4/f8/i4/i8.
fn npy_table(bytes: &[u8]) -> Result<(Vec<f64>, usize, bool), String> {
    let major = *bytes.get(6).ok_or("truncated NPY header")?;
    let (len, start) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            let b = bytes.get(8..12).ok_or("truncated NPY header")?;
            (u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize, 12)
        }
        v => return Err(format!("NPY version {v} is not supported")),
    };
    let header = bytes
        .get(start..start + len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated NPY header")?;
    let field = |name: &str| -> Option<&str> {
        let i = header.find(&format!("'{name}'"))?;
        Some(header[i + name.len() + 2..].trim_start_matches([':', ' ']))
    };
    let descr = field("descr").ok_or("NPY header without descr")?;
    let (size, integer) = match descr.get(..5) {
        Some("'<f4'") => (4, false),
        Some("'<f8'") => (8, false),
        Some("'<i4'") => (4, true),
        Some("'<i8'") => (8, true),
        _ => {
            return Err(format!(
                "NPY dtype {descr:.8} is not one of <f4 <f8 <i4 <i8"
            ));
        }
    };
    if field("fortran_order").is_some_and(|f| f.starts_with("True")) {
        return Err("Fortran-ordered NPY arrays are not supported".into());
    }
    let shape_text = field("shape").ok_or("NPY header without shape")?;
    let shape_text = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or("malformed NPY shape")?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("malformed NPY shape ({shape_text})"))
        })
        .collect::<Result<_, _>>()?;
    let (n, cols) = match shape.as_slice() {
        &[n, d] | &[1, n, d] => (n, d),
        other => return Err(format!("NPY shape {other:?}: expected (N, d) or (1, N, d)")),
    };
    let count = n.checked_mul(cols).ok_or("NPY shape overflows")?;
    let data = &bytes[start + len..];
    if data.len() != count * size {
        return Err(format!(
            "NPY data holds {} bytes where the shape needs {}",
            data.len(),
            count * size
        ));
    }
    let values = data
        .chunks_exact(size)
        .map(|c| match (size, integer) {
            (4, false) => f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            (8, false) => f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
            (4, true) => f64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            _ => i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f64,
        })
        .collect();
    Ok((values, cols, integer))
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
    }
}
