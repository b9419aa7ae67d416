//! Point-cloud readers: PLY (ASCII and binary little-endian), PCD (ASCII and binary), NPY
//! (f32/f64 `(N, 3)`) and XYZ text, and [`read_cloud_file`] choosing one by extension. Only
//! `x y z` are read; other properties are skipped.

use std::path::Path;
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

/// Reads a `.npy` array of shape `(N, 3)`, little-endian f32 or f64, C order (through
/// [`parse_npy`](super::parse_npy), the workspace's one NPY reader).
///
/// # Errors
/// [`PreprocessError::Cloud`] for a bad magic or header, another dtype, Fortran order,
/// another shape, or a truncated body, naming the field.
pub fn read_npy(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let array = super::parse_npy(bytes)?;
    if array.dtype.is_integer() {
        return Err(bad(
            "npy",
            std::format!(
                "dtype `{}`: point coordinates must be <f4 or <f8",
                array.dtype.name()
            ),
        ));
    }
    if !matches!(array.shape[..], [_, 3]) {
        return Err(bad(
            "npy",
            std::format!("shape {:?} is not (N, 3)", array.shape),
        ));
    }
    Ok(array
        .values_f64()
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect())
}

/// One PLY element of the header: its name, row count and properties
/// (`None` size for a list property).
struct PlyElement<'h> {
    name: &'h str,
    count: usize,
    props: Vec<(Option<usize>, &'h str, &'h str)>,
}

fn ply_scalar_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "char" | "uchar" | "int8" | "uint8" => 1,
        "short" | "ushort" | "int16" | "uint16" => 2,
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

/// Reads the `vertex` element's `x y z` (float or double) from an ASCII, binary
/// little-endian or binary big-endian PLY; other properties and elements are skipped
/// (elements before the vertices too, unless they hold list properties in a binary file,
/// whose length is only known by reading them).
///
/// # Errors
/// [`PreprocessError::Cloud`] for a malformed header, a missing coordinate, a property
/// type it cannot size, or a truncated body.
pub fn read_ply(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let err = |p: &str| bad("ply", p);
    let end = b"end_header";
    let split = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or_else(|| err("no end_header"))?;
    let header = core::str::from_utf8(&bytes[..split]).map_err(|_| err("header not UTF-8"))?;
    let mut body = &bytes[split + end.len()..];
    body = body.strip_prefix(b"\r").unwrap_or(body);
    body = body
        .strip_prefix(b"\n")
        .ok_or_else(|| err("end_header is not followed by a newline"))?;
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(err("no ply magic"));
    }
    // `None` ascii, `Some(false)` little-endian, `Some(true)` big-endian.
    let mut format: Option<Option<bool>> = None;
    let mut elements: Vec<PlyElement<'_>> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words[..] {
            ["format", "ascii", _] => format = Some(None),
            ["format", "binary_little_endian", _] => format = Some(Some(false)),
            ["format", "binary_big_endian", _] => format = Some(Some(true)),
            ["format", other, _] => return Err(err(&std::format!("format {other}"))),
            ["element", name, n] => elements.push(PlyElement {
                name,
                count: n
                    .parse::<usize>()
                    .map_err(|_| err(&std::format!("bad count of element {name}")))?,
                props: Vec::new(),
            }),
            ["property", "list", _, _, name] => elements
                .last_mut()
                .ok_or_else(|| err("a property before any element"))?
                .props
                .push((None, "list", name)),
            ["property", ty, name] => {
                let size =
                    ply_scalar_size(ty).ok_or_else(|| err(&std::format!("property type {ty}")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| err("a property before any element"))?
                    .props
                    .push((Some(size), ty, name));
            }
            _ => {}
        }
    }
    let format = format.ok_or_else(|| err("no format line"))?;
    let at = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| err("no vertex element"))?;
    let vertex = &elements[at];
    if vertex.props.iter().any(|p| p.0.is_none()) {
        return Err(err("list property on vertex"));
    }
    let n = vertex.count;
    let mut index = [0usize; 3];
    for (slot, axis) in index.iter_mut().zip(["x", "y", "z"]) {
        *slot = vertex
            .props
            .iter()
            .position(|p| p.2 == axis)
            .ok_or_else(|| err(&std::format!("no property {axis}")))?;
        if !matches!(
            vertex.props[*slot].1,
            "float" | "float32" | "double" | "float64"
        ) {
            return Err(err(&std::format!("{axis} is not float or double")));
        }
    }
    let mut points = Vec::with_capacity(n.min(1 << 20));
    let Some(big_endian) = format else {
        let text = core::str::from_utf8(body).map_err(|_| err("body not UTF-8"))?;
        let mut rows = text.lines().filter(|l| !l.trim().is_empty());
        let skip = elements[..at]
            .iter()
            .try_fold(0usize, |sum, e| sum.checked_add(e.count))
            .ok_or_else(|| err("the counts of the elements before the vertices overflow"))?;
        for _ in 0..skip {
            rows.next().ok_or_else(|| err("truncated body"))?;
        }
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
        return Ok(points);
    };
    let stride_of = |e: &PlyElement<'_>| -> Result<usize, PreprocessError> {
        e.props.iter().try_fold(0usize, |sum, p| {
            // Sizes are at most 8, but a header may list any number of properties.
            p.0.map(|s| sum.saturating_add(s)).ok_or_else(|| {
                err(&std::format!(
                    "element {} has a list property and precedes the vertices in a binary file",
                    e.name
                ))
            })
        })
    };
    let mut start = 0usize;
    for e in &elements[..at] {
        start = e
            .count
            .checked_mul(stride_of(e)?)
            .and_then(|len| start.checked_add(len))
            .ok_or_else(|| err("element sizes overflow"))?;
    }
    let stride = stride_of(vertex)?;
    let offsets: Vec<usize> = vertex
        .props
        .iter()
        .scan(0usize, |o, p| {
            let at = *o;
            *o = o.saturating_add(p.0.unwrap_or(0));
            Some(at)
        })
        .collect();
    let need = n
        .checked_mul(stride)
        .and_then(|len| len.checked_add(start))
        .ok_or_else(|| err("vertex count overflows"))?;
    if body.len() < need {
        return Err(err("truncated body"));
    }
    for row in body[start..need].chunks_exact(stride.max(1)) {
        let mut p = [0.0; 3];
        for (v, &i) in p.iter_mut().zip(&index) {
            let mut c = [0u8; 8];
            let size = vertex.props[i].0.unwrap_or(0);
            c[..size].copy_from_slice(&row[offsets[i]..offsets[i] + size]);
            if big_endian {
                c[..size].reverse();
            }
            *v = match size {
                4 => f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
                _ => f64::from_le_bytes(c),
            };
        }
        points.push(p);
    }
    Ok(points)
}

/// One PCD field: its name, byte size, type letter (`F`, `I`, `U`) and element count.
struct PcdField<'a> {
    name: &'a str,
    size: usize,
    kind: &'a str,
    count: usize,
}

/// Reads `x y z` from a PCD v0.7 file (PCL's format), `DATA ascii` or `DATA binary`.
///
/// The header's `FIELDS`, `SIZE`, `TYPE`, `COUNT` (default 1 each), `WIDTH`, `HEIGHT` and
/// `POINTS` (default `WIDTH · HEIGHT`) are read; `x`, `y` and `z` may sit anywhere among
/// other fields (`rgb`, `intensity`, `normal_x`, …) and must be `F` of size 4 or 8 with
/// count 1. Rows whose x, y or z is NaN are dropped: PCL writes NaN for the invalid points
/// of organised clouds (depth-camera holes), and they are not points.
///
/// # Errors
/// [`PreprocessError::Cloud`] naming the header line, field or row at fault: a missing or
/// malformed header line, `POINTS` ≠ `WIDTH · HEIGHT`, a missing or non-float coordinate,
/// a truncated body, a bad ASCII number, or `DATA binary_compressed` (not supported:
/// convert it with `pcl_convert_pcd_ascii_binary in.pcd out.pcd 1`).
pub fn read_pcd(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let err = |p: String| bad("pcd", p);
    let mut fields: Vec<&str> = Vec::new();
    let (mut sizes, mut kinds, mut counts) = (Vec::new(), Vec::new(), None);
    let (mut width, mut height, mut points) = (None, None, None);
    let mut rest = bytes;
    let mut line_no = 0;
    // Header lines, up to and including `DATA`; the body starts right after its newline.
    let data = loop {
        line_no += 1;
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return Err(err("no DATA line ends the header".to_string()));
        };
        let (raw, tail) = (&rest[..end], &rest[end + 1..]);
        rest = tail;
        let line = core::str::from_utf8(raw)
            .map_err(|_| err(std::format!("header line {line_no} is not UTF-8")))?;
        let line = line.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        let values: Vec<&str> = words.collect();
        let number = |what: &str| -> Result<usize, PreprocessError> {
            match values[..] {
                [v] => v
                    .parse()
                    .map_err(|_| err(std::format!("{what} {v:?} is not a count"))),
                _ => Err(err(std::format!("{what} needs one value, line {line_no}"))),
            }
        };
        let numbers = |what: &str| -> Result<Vec<usize>, PreprocessError> {
            values
                .iter()
                .map(|v| {
                    v.parse()
                        .map_err(|_| err(std::format!("{what} entry {v:?} is not a count")))
                })
                .collect()
        };
        match key.to_ascii_uppercase().as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => fields = values.clone(),
            "SIZE" => sizes = numbers("SIZE")?,
            "TYPE" => kinds = values.clone(),
            "COUNT" => counts = Some(numbers("COUNT")?),
            "WIDTH" => width = Some(number("WIDTH")?),
            "HEIGHT" => height = Some(number("HEIGHT")?),
            "POINTS" => points = Some(number("POINTS")?),
            "DATA" => {
                break values
                    .first()
                    .map(|v| v.to_ascii_lowercase())
                    .unwrap_or_default();
            }
            // As PCL: other keys are not errors.
            _ => {}
        }
    };
    if fields.is_empty() {
        return Err(err("no FIELDS line".to_string()));
    }
    let counts = counts.unwrap_or_else(|| std::vec![1; fields.len()]);
    for (what, n) in [
        ("SIZE", sizes.len()),
        ("TYPE", kinds.len()),
        ("COUNT", counts.len()),
    ] {
        if n != fields.len() {
            return Err(err(std::format!(
                "{what} has {n} entries for {} FIELDS",
                fields.len()
            )));
        }
    }
    let (Some(width), Some(height)) = (width, height) else {
        return Err(err("WIDTH and HEIGHT are required".to_string()));
    };
    let n = width
        .checked_mul(height)
        .ok_or_else(|| err("WIDTH · HEIGHT overflows".to_string()))?;
    let n = match points {
        Some(p) if p != n => {
            return Err(err(std::format!(
                "POINTS {p} but WIDTH · HEIGHT is {width} · {height} = {n}"
            )));
        }
        _ => n,
    };
    let fields: Vec<PcdField<'_>> = fields
        .iter()
        .zip(&sizes)
        .zip(&kinds)
        .zip(&counts)
        .map(|(((&name, &size), &kind), &count)| PcdField {
            name,
            size,
            kind,
            count,
        })
        .collect();
    // Element offset (for ASCII, in values; for binary, in bytes) of each coordinate.
    let mut value_at = [0usize; 3];
    let mut byte_at = [0usize; 3];
    let mut size_of = [0usize; 3];
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        let i = fields
            .iter()
            .position(|f| f.name == axis)
            .ok_or_else(|| err(std::format!("no field {axis}")))?;
        let f = &fields[i];
        if !f.kind.eq_ignore_ascii_case("F") || !matches!(f.size, 4 | 8) || f.count != 1 {
            return Err(err(std::format!(
                "field {axis} is TYPE {} SIZE {} COUNT {}, not one F4 or F8",
                f.kind,
                f.size,
                f.count
            )));
        }
        value_at[k] = fields[..i]
            .iter()
            .try_fold(0usize, |sum, f| sum.checked_add(f.count))
            .ok_or_else(|| err(std::format!("the COUNTs before field {axis} overflow")))?;
        byte_at[k] = byte_offset(&fields[..i]).ok_or_else(|| {
            err(std::format!(
                "SIZE × COUNT of the fields before {axis} overflows"
            ))
        })?;
        size_of[k] = f.size;
    }
    let mut cloud = Vec::with_capacity(n.min(1 << 20));
    match data.as_str() {
        "ascii" => {
            let per_row = fields
                .iter()
                .try_fold(0usize, |sum, f| sum.checked_add(f.count))
                .ok_or_else(|| err("the sum of COUNT overflows".to_string()))?;
            let text = core::str::from_utf8(rest).map_err(|_| err("body not UTF-8".to_string()))?;
            let mut rows = text.lines().filter(|l| !l.trim().is_empty());
            for row in 0..n {
                let line = rows
                    .next()
                    .ok_or_else(|| err(std::format!("truncated body: {row} of {n} points")))?;
                let values: Vec<&str> = line.split_whitespace().collect();
                if values.len() != per_row {
                    return Err(err(std::format!(
                        "point {row}: {} values where the fields need {per_row}",
                        values.len()
                    )));
                }
                let mut p = [0.0; 3];
                for (v, &at) in p.iter_mut().zip(&value_at) {
                    *v = values[at].parse().map_err(|_| {
                        err(std::format!(
                            "point {row}: {:?} is not a number",
                            values[at]
                        ))
                    })?;
                }
                cloud.push(p);
            }
        }
        "binary" => {
            let stride = byte_offset(&fields)
                .ok_or_else(|| err("the row size (SIZE × COUNT summed) overflows".to_string()))?;
            let need = n
                .checked_mul(stride)
                .ok_or_else(|| err("POINTS · row size overflows".to_string()))?;
            if rest.len() < need {
                return Err(err(std::format!(
                    "truncated body: {} bytes where {n} points of {stride} bytes need {need}",
                    rest.len()
                )));
            }
            for row in rest[..need].chunks_exact(stride.max(1)) {
                let mut p = [0.0; 3];
                for ((v, &at), &size) in p.iter_mut().zip(&byte_at).zip(&size_of) {
                    // Sizes are 4 or 8 (checked above).
                    *v = match row[at..at + size] {
                        [a, b, c, d] => f64::from(f32::from_le_bytes([a, b, c, d])),
                        [a, b, c, d, e, f, g, h] => f64::from_le_bytes([a, b, c, d, e, f, g, h]),
                        _ => f64::NAN,
                    };
                }
                cloud.push(p);
            }
        }
        "binary_compressed" => {
            return Err(err(
                "DATA binary_compressed is not supported: convert it with \
                 `pcl_convert_pcd_ascii_binary in.pcd out.pcd 1` (binary) or `0` (ascii)"
                    .to_string(),
            ));
        }
        other => return Err(err(std::format!("DATA {other:?} is not ascii or binary"))),
    }
    cloud.retain(|p| !p.iter().any(|v| v.is_nan()));
    Ok(cloud)
}

/// Bytes of `fields` in one binary row (`Σ SIZE · COUNT`), `None` when it overflows.
fn byte_offset(fields: &[PcdField<'_>]) -> Option<usize> {
    fields.iter().try_fold(0usize, |sum, f| {
        f.size.checked_mul(f.count).and_then(|b| sum.checked_add(b))
    })
}

/// The extensions [`read_cloud_file`] reads, as its errors list them.
pub const CLOUD_EXTENSIONS: &str = ".ply, .pcd, .npy, .xyz, .txt";

/// One of the byte readers above.
type CloudReader = fn(&[u8]) -> Result<Vec<[f64; 3]>, PreprocessError>;

/// Reads a point cloud from a file, choosing the reader by extension (any case): `.ply`
/// ([`read_ply`]), `.pcd` ([`read_pcd`]), `.npy` ([`read_npy`]), `.xyz` / `.txt`
/// ([`read_xyz`]).
///
/// # Errors
/// [`PreprocessError::CloudExtension`] for another extension (before touching the file),
/// [`PreprocessError::Io`] naming the path when it cannot be read, and the reader's own
/// [`PreprocessError::Cloud`].
pub fn read_cloud_file(path: &Path) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let read: CloudReader = match ext.as_str() {
        "ply" => read_ply,
        "pcd" => read_pcd,
        "npy" => read_npy,
        "xyz" | "txt" => |bytes| {
            let text = core::str::from_utf8(bytes)
                .map_err(|_| bad("xyz", "the file is not UTF-8 text"))?;
            read_xyz(text)
        },
        _ => {
            return Err(PreprocessError::CloudExtension {
                path: path.to_path_buf(),
                supported: CLOUD_EXTENSIONS,
            });
        }
    };
    let bytes = crate::read_file_bounded(path, "point cloud", crate::MAX_CLOUD_FILE_BYTES)
        .map_err(|e| PreprocessError::Io {
            path: path.to_path_buf(),
            reason: e.problem.to_string(),
        })?;
    read(&bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn ply_big_endian_and_leading_elements_are_read() {
        let header = b"ply\nformat binary_big_endian 1.0\ncomment x\nelement camera 1\nproperty float f\nproperty uchar k\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
        let mut bin = header.to_vec();
        bin.extend(1.5f32.to_be_bytes());
        bin.push(7);
        for p in [[1.0f64, 2.0, 3.0], [-4.0, 0.5, 6.25]] {
            bin.extend(p[0].to_be_bytes());
            bin.extend((p[1] as f32).to_be_bytes());
            bin.extend((p[2] as f32).to_be_bytes());
        }
        bin.extend([3, 0, 0, 0, 0]);
        assert_eq!(
            read_ply(&bin).unwrap(),
            vec![[1.0, 2.0, 3.0], [-4.0, 0.5, 6.25]]
        );
        let ascii = b"ply\r\nformat ascii 1.0\r\nelement camera 1\r\nproperty float f\r\nelement vertex 1\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nend_header\r\n9\r\n1 2 3\r\n";
        assert_eq!(read_ply(ascii).unwrap(), vec![[1.0, 2.0, 3.0]]);
        let listed = b"ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list uchar int v\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
        let e = read_ply(listed).unwrap_err().to_string();
        assert!(e.contains("face") && e.contains("list"), "{e}");
    }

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
mod pcd_tests {
    use super::*;

    const FIELDS: &str =
        "FIELDS intensity x y z rgb\nSIZE 2 4 8 4 4\nTYPE U F F F F\nCOUNT 1 1 1 1 1\n";

    /// A PCD with `intensity` (u16) before and a packed `rgb` after the coordinates, and a
    /// double-precision y.
    fn pcd(data: &str, width: usize, height: usize, body: &[u8]) -> Vec<u8> {
        let mut v = std::format!(
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n{FIELDS}WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA {data}\n",
            width * height
        )
        .into_bytes();
        v.extend_from_slice(body);
        v
    }

    fn binary_row(p: [f64; 3]) -> Vec<u8> {
        let mut row = 7u16.to_le_bytes().to_vec();
        row.extend((p[0] as f32).to_le_bytes());
        row.extend(p[1].to_le_bytes());
        row.extend((p[2] as f32).to_le_bytes());
        row.extend(4.2108e6f32.to_le_bytes());
        row
    }

    fn problem(r: Result<Vec<[f64; 3]>, PreprocessError>) -> String {
        match r {
            Err(PreprocessError::Cloud {
                format: "pcd",
                problem,
            }) => problem,
            other => panic!("expected a pcd error, got {other:?}"),
        }
    }

    #[test]
    fn ascii_and_binary_pcd_with_extra_fields_agree() {
        let want = vec![[1.0, 2.0, 3.0], [-0.5, 0.1, 4.5]];
        let ascii = pcd(
            "ascii",
            2,
            1,
            b"7 1 2 3 4.2108e+06\n12 -0.5 0.1 4.5 4.2108e+06\n",
        );
        assert_eq!(read_pcd(&ascii).unwrap(), want);
        let body: Vec<u8> = want.iter().flat_map(|&p| binary_row(p)).collect();
        let binary = pcd("binary", 1, 2, &body);
        let got = read_pcd(&binary).unwrap();
        assert_eq!(got.len(), 2);
        // x and z went through f32, y is f64.
        assert_eq!(got[1], [-0.5, 0.1, 4.5]);
        assert_eq!(got[0], [1.0, 2.0, 3.0]);
    }

    #[test]
    fn nan_rows_of_organised_clouds_are_dropped() {
        let ascii = pcd(
            "ascii",
            2,
            2,
            b"1 nan nan nan 0\n1 1 2 3 0\n1 4 NaN 6 0\n1 7 8 9 0\n",
        );
        assert_eq!(
            read_pcd(&ascii).unwrap(),
            vec![[1.0, 2.0, 3.0], [7.0, 8.0, 9.0]]
        );
        let mut body = binary_row([f64::NAN, 0.0, 0.0]);
        body.extend(binary_row([1.0, 2.0, 3.0]));
        assert_eq!(
            read_pcd(&pcd("binary", 2, 1, &body)).unwrap(),
            vec![[1.0, 2.0, 3.0]]
        );
    }

    #[test]
    fn truncated_bodies_name_the_shortfall() {
        let body: Vec<u8> = binary_row([1.0, 2.0, 3.0]);
        let p = problem(read_pcd(&pcd("binary", 2, 1, &body)));
        assert!(p.contains("truncated") && p.contains("44"), "{p}");
        let p = problem(read_pcd(&pcd("ascii", 2, 1, b"7 1 2 3 0\n")));
        assert!(p.contains("truncated") && p.contains("1 of 2"), "{p}");
        let p = problem(read_pcd(&pcd("ascii", 1, 1, b"7 1 2 3\n")));
        assert!(p.contains("point 0") && p.contains("need 5"), "{p}");
        let p = problem(read_pcd(&pcd("ascii", 1, 1, b"7 1 two 3 0\n")));
        assert!(p.contains("\"two\""), "{p}");
    }

    #[test]
    fn bad_headers_are_refused_by_name() {
        let with = |header: &str| {
            let mut v = header.as_bytes().to_vec();
            v.extend_from_slice(b"1 2 3\n");
            read_pcd(&v)
        };
        let ok = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n";
        assert_eq!(
            with(ok).unwrap(),
            vec![[1.0, 2.0, 3.0]],
            "COUNT and POINTS default"
        );
        let cases = [
            (
                "SIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n",
                "no FIELDS",
            ),
            (
                "FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n",
                "SIZE has 2",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F I\nWIDTH 1\nHEIGHT 1\nDATA ascii\n",
                "field z",
            ),
            (
                "FIELDS x y w\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n",
                "no field z",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nHEIGHT 1\nDATA ascii\n",
                "WIDTH and HEIGHT",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 2\nDATA ascii\n",
                "POINTS 2",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH one\nHEIGHT 1\nDATA ascii\n",
                "WIDTH \"one\"",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA binary_compressed\n",
                "pcl_convert_pcd_ascii_binary",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA zip\n",
                "\"zip\"",
            ),
            (
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\n",
                "no DATA",
            ),
        ];
        for (header, want) in cases {
            let p = problem(with(header));
            assert!(p.contains(want), "{header:?}: {p}");
        }
        assert!(read_pcd(b"").is_err());
    }

    #[test]
    fn cloud_files_dispatch_on_the_extension() {
        let dir = std::env::temp_dir().join(std::format!("unicorrn-cloud-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, bytes: &[u8]| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            path
        };
        let want = vec![[1.0, 2.0, 3.0]];
        let files = [
            write("a.PCD", &pcd("ascii", 1, 1, b"7 1 2 3 0\n")),
            write("a.xyz", b"1 2 3\n"),
            write("a.txt", b"1 2 3 # comment\n"),
            write(
                "a.ply",
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n",
            ),
        ];
        for path in &files {
            assert_eq!(read_cloud_file(path).unwrap(), want, "{}", path.display());
        }
        let obj = write("a.obj", b"v 1 2 3\n");
        let e = read_cloud_file(&obj).unwrap_err();
        assert!(matches!(e, PreprocessError::CloudExtension { .. }));
        assert!(
            e.to_string().contains(".pcd") && e.to_string().contains("a.obj"),
            "{e}"
        );
        let missing = dir.join("missing.npy");
        match read_cloud_file(&missing) {
            Err(PreprocessError::Io { path, .. }) => assert_eq!(path, missing),
            other => panic!("{other:?}"),
        }
        let bad = write("bad.xyz", b"\xff\xfe\n");
        assert!(matches!(
            read_cloud_file(&bad),
            Err(PreprocessError::Cloud { format: "xyz", .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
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
