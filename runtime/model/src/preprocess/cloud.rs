//! Point-cloud readers: PLY (ASCII and binary little-endian), NPY (f32/f64 `(N, 3)`) and
//! XYZ text. Only `x y z` are read; other properties are skipped.

use std::string::{String, ToString};
use std::vec::Vec;

use super::PreprocessError;

fn bad(format: &'static str, problem: impl Into<String>) -> PreprocessError {
    PreprocessError::Cloud {
        format,
        problem: problem.into(),
    }
}

/// Reads `x y z` per line; blank lines and `#` comments are skipped, extra columns ignored.
///
/// # Errors
/// [`PreprocessError::Cloud`] naming the first line that has fewer than three numbers.
pub fn read_xyz(text: &str) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split_whitespace().map(str::parse::<f64>);
        let mut p = [0.0; 3];
        for v in &mut p {
            *v = match fields.next() {
                Some(Ok(x)) => x,
                _ => {
                    return Err(bad(
                        "xyz",
                        std::format!("line {}: not three numbers", n + 1),
                    ));
                }
            };
        }
        points.push(p);
    }
    Ok(points)
}

/// Reads a `.npy` array of shape `(N, 3)`, little-endian f32 or f64, C order.
///
/// # Errors
/// [`PreprocessError::Cloud`] for a bad magic or header, another dtype, Fortran order,
/// another shape, or a truncated body.
pub fn read_npy(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let err = |p: &str| bad("npy", p);
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(err("no NUMPY magic"));
    }
    let (len, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(err("unsupported version")),
    };
    let header = bytes
        .get(start..start + len)
        .and_then(|h| core::str::from_utf8(h).ok())
        .ok_or_else(|| err("truncated header"))?;
    let body = &bytes[start + len..];
    let width = if header.contains("'<f4'") {
        4
    } else if header.contains("'<f8'") {
        8
    } else {
        return Err(err("dtype is not little-endian f32 or f64"));
    };
    if !header.contains("'fortran_order': False") {
        return Err(err("not C order"));
    }
    let shape = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .map(|s| s.trim().trim_start_matches('(').to_string())
        .ok_or_else(|| err("no shape"))?;
    let dims: Vec<&str> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    let n = match dims[..] {
        [n, "3"] => n.parse::<usize>().map_err(|_| err("bad shape"))?,
        _ => return Err(err("shape is not (N, 3)")),
    };
    if n.checked_mul(3 * width) != Some(body.len()) {
        return Err(err("body length does not match the shape"));
    }
    Ok(body
        .chunks_exact(3 * width)
        .map(|row| {
            let mut p = [0.0; 3];
            for (v, c) in p.iter_mut().zip(row.chunks_exact(width)) {
                *v = match *c {
                    [a, b, c, d] => f64::from(f32::from_le_bytes([a, b, c, d])),
                    [a, b, c, d, e, f, g, h] => f64::from_le_bytes([a, b, c, d, e, f, g, h]),
                    _ => 0.0,
                };
            }
            p
        })
        .collect())
}

/// Reads the `vertex` element's `x y z` (float or double) from an ASCII or
/// binary little-endian PLY; other properties and elements after the vertices are ignored.
///
/// # Errors
/// [`PreprocessError::Cloud`] for a malformed header, a missing coordinate, a property
/// type it cannot size, big-endian data, or a truncated body.
pub fn read_ply(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let err = |p: &str| bad("ply", p);
    let end = b"end_header\n";
    let split = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or_else(|| err("no end_header"))?;
    let header = core::str::from_utf8(&bytes[..split]).map_err(|_| err("header not UTF-8"))?;
    let body = &bytes[split + end.len()..];
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(err("no ply magic"));
    }
    let mut ascii = None;
    let mut count = None;
    let mut in_vertex = false;
    // (byte size, type, name) of each vertex property, in file order.
    let mut props: Vec<(usize, String, String)> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words[..] {
            ["format", "ascii", _] => ascii = Some(true),
            ["format", "binary_little_endian", _] => ascii = Some(false),
            ["format", other, _] => return Err(err(&std::format!("format {other}"))),
            ["element", name, n] => {
                if count.is_some() && in_vertex {
                    in_vertex = false;
                } else if name == "vertex" {
                    count = Some(n.parse::<usize>().map_err(|_| err("bad vertex count"))?);
                    in_vertex = true;
                } else if count.is_none() {
                    return Err(err("an element precedes the vertices"));
                }
            }
            ["property", "list", ..] if in_vertex => return Err(err("list property on vertex")),
            ["property", ty, name] if in_vertex => {
                let size = match ty {
                    "char" | "uchar" | "int8" | "uint8" => 1,
                    "short" | "ushort" | "int16" | "uint16" => 2,
                    "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
                    "double" | "float64" => 8,
                    _ => return Err(err(&std::format!("property type {ty}"))),
                };
                props.push((size, ty.to_string(), name.to_string()));
            }
            _ => {}
        }
    }
    let ascii = ascii.ok_or_else(|| err("no format line"))?;
    let n = count.ok_or_else(|| err("no vertex element"))?;
    let mut index = [0usize; 3];
    for (slot, axis) in index.iter_mut().zip(["x", "y", "z"]) {
        *slot = props
            .iter()
            .position(|p| p.2 == axis)
            .ok_or_else(|| err(&std::format!("no property {axis}")))?;
        if !matches!(
            props[*slot].1.as_str(),
            "float" | "float32" | "double" | "float64"
        ) {
            return Err(err(&std::format!("{axis} is not float or double")));
        }
    }
    let mut points = Vec::with_capacity(n.min(1 << 20));
    if ascii {
        let text = core::str::from_utf8(body).map_err(|_| err("body not UTF-8"))?;
        let mut rows = text.lines().filter(|l| !l.trim().is_empty());
        for _ in 0..n {
            let row: Vec<&str> = rows
                .next()
                .ok_or_else(|| err("truncated body"))?
                .split_whitespace()
                .collect();
            let mut p = [0.0; 3];
            for (v, &i) in p.iter_mut().zip(&index) {
                *v = row
                    .get(i)
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| err("bad vertex row"))?;
            }
            points.push(p);
        }
    } else {
        let stride: usize = props.iter().map(|p| p.0).sum();
        let offsets: Vec<usize> = props
            .iter()
            .scan(0, |o, p| {
                let at = *o;
                *o += p.0;
                Some(at)
            })
            .collect();
        let need = n
            .checked_mul(stride)
            .ok_or_else(|| err("vertex count overflows"))?;
        if body.len() < need {
            return Err(err("truncated body"));
        }
        for row in body[..need].chunks_exact(stride.max(1)) {
            let mut p = [0.0; 3];
            for (v, &i) in p.iter_mut().zip(&index) {
                let c = &row[offsets[i]..offsets[i] + props[i].0];
                *v = match *c {
                    [a, b, c, d] => f64::from(f32::from_le_bytes([a, b, c, d])),
                    [a, b, c, d, e, f, g, h] => f64::from_le_bytes([a, b, c, d, e, f, g, h]),
                    _ => 0.0,
                };
            }
            points.push(p);
        }
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_and_binary_ply_agree() {
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty uchar r\nproperty float y\nproperty double z\nend_header\n1 7 2 3\n-0.5 8 0.25 4.5\n";
        let want = vec![[1.0, 2.0, 3.0], [-0.5, 0.25, 4.5]];
        assert_eq!(read_ply(ascii).unwrap(), want);
        let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty uchar r\nproperty float y\nproperty double z\nend_header\n".to_vec();
        for p in &want {
            bin.extend((p[0] as f32).to_le_bytes());
            bin.push(9);
            bin.extend((p[1] as f32).to_le_bytes());
            bin.extend(p[2].to_le_bytes());
        }
        assert_eq!(read_ply(&bin).unwrap(), want);
        assert!(matches!(
            read_ply(&bin[..bin.len() - 1]),
            Err(PreprocessError::Cloud { .. })
        ));
        assert!(matches!(
            read_ply(b"ply\nformat ascii 1.0\n"),
            Err(PreprocessError::Cloud { .. })
        ));
    }

    #[test]
    fn xyz_skips_comments_and_names_bad_lines() {
        let pts = read_xyz("# header\n1 2 3\n\n4 5 6 # tail\n").unwrap();
        assert_eq!(pts, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert!(matches!(
            read_xyz("1 2\n"),
            Err(PreprocessError::Cloud { .. })
        ));
    }

    #[test]
    fn npy_rejects_other_dtypes_and_shapes() {
        let npy = |descr: &str, shape: &str, body: &[u8]| {
            let h = std::format!(
                "{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}\n"
            );
            let mut v = b"\x93NUMPY\x01\x00".to_vec();
            v.extend((h.len() as u16).to_le_bytes());
            v.extend(h.as_bytes());
            v.extend(body);
            v
        };
        let body: Vec<u8> = [1.0f64, 2.0, 3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            read_npy(&npy("<f8", "(1, 3)", &body)).unwrap(),
            vec![[1.0, 2.0, 3.0]]
        );
        assert!(read_npy(&npy("<i8", "(1, 3)", &body)).is_err());
        assert!(read_npy(&npy("<f8", "(3,)", &body)).is_err());
        assert!(read_npy(&npy("<f8", "(2, 3)", &body)).is_err());
    }
}

#[cfg(test)]
mod asset_tests {
    use super::*;

    fn asset(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/assets/modelnet_pair")
            .join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    #[test]
    fn modelnet_ply_normalises_and_grids_like_the_reference() {
        for side in ["src", "tgt"] {
            let raw = read_ply(&asset(&std::format!("{side}.ply"))).unwrap();
            let raw: Vec<[f32; 3]> = raw.iter().map(|p| p.map(|v| v as f32)).collect();
            let (normed, _) = unicorrn_geometry::normalize_coord(&raw).unwrap();
            let reference = read_npy(&asset(&std::format!("{side}_pcd.npy"))).unwrap();
            assert_eq!(normed.len(), reference.len());
            for (a, b) in normed.iter().zip(&reference) {
                for k in 0..3 {
                    assert!((f64::from(a[k]) - b[k]).abs() <= 4.0 * f64::from(f32::EPSILON));
                }
            }
            let grid = unicorrn_geometry::grid_sample(&normed, 0.02).unwrap();
            // Stored as float64 with integral values.
            let want = read_npy(&asset(&std::format!("{side}_grid_coord.npy"))).unwrap();
            let ints: Vec<f64> = want.iter().flatten().copied().collect();
            let ours: Vec<f64> = grid.iter().flatten().map(|&v| f64::from(v)).collect();
            assert_eq!(ours, ints, "{side}");
        }
    }
}
