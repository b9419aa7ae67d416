//! Reading the user's files: images, point clouds and query lists (their formats are read
//! by `unicorrn_model`), each error naming the file.

use std::path::Path;

use unicorrn_model::{
    MAX_IMAGE_FILE_BYTES, MAX_TABLE_FILE_BYTES, QueryTable, RgbImage, decode_image,
    parse_query_table, read_file_sniffed,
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

/// Reads a point cloud (`.ply`, `.pcd`, `.npy`, `.xyz`/`.txt`) as f64 points (the values
/// of an f32 file exactly; the pipeline keeps f64-only values f64).
///
/// # Errors
/// [`CliError`] naming the file and the problem.
pub fn read_cloud(path: &Path) -> Result<Vec<[f64; 3]>, CliError> {
    unicorrn_model::read_cloud_file(path)
        .map_err(|e| CliError::new(format!("point cloud {}: {e}", path.display())))
}

/// f32 points as f64.
pub fn widen(points: &[[f32; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|p| p.map(f64::from)).collect()
}

/// Points rounded to f32, as the shared-memory protocol carries them.
pub fn narrow(points: &[[f64; 3]]) -> Vec<[f32; 3]> {
    points.iter().map(|p| p.map(|v| v as f32)).collect()
}

/// A query file ([`parse_query_table`]): one query per row, `x,y` (pixels) or `x,y,z`
/// (points), comma- or space-separated text with an optional header line, or an NPY array
/// `(N, d)` / `(1, N, d)`. Integer text or an integer NPY dtype gives integer pixel queries (the
/// official README's kind); anything else sub-pixel ones.
pub enum QueryFile {
    /// Two columns.
    Pixels(Queries2d),
    /// Three columns.
    Points(Vec<[f64; 3]>),
}

/// Reads a query file (see [`QueryFile`]).
///
/// # Errors
/// [`CliError`] naming the file, and the row for a malformed one.
pub fn read_queries(path: &Path) -> Result<QueryFile, CliError> {
    let bytes = read(path, "query file", MAX_TABLE_FILE_BYTES, &table_signature)?;
    let named = |problem: String| CliError::new(format!("queries {}: {problem}", path.display()));
    let QueryTable {
        values: rows,
        cols,
        integer,
    } = parse_query_table(&bytes).map_err(|e| named(e.to_string()))?;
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
            rows.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect(),
        )),
        c => Err(named(format!(
            "rows of {c} values; expected x,y (pixels) or x,y,z (points)"
        ))),
    }
}
