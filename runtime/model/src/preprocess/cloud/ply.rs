//! PLY: the header (format and elements with their properties), then the `vertex` rows,
//! from ASCII text or binary rows of either byte order.

use std::vec::Vec;

use super::{PreprocessError, bad};

fn err(problem: &str) -> PreprocessError {
    bad("ply", problem)
}

/// How the body is stored (`format` header line).
#[derive(Clone, Copy)]
enum PlyFormat {
    Ascii,
    Binary { big_endian: bool },
}

/// One PLY element of the header: its name, row count and properties
/// (`None` size for a list property).
struct PlyElement<'h> {
    name: &'h str,
    count: usize,
    props: Vec<(Option<usize>, &'h str, &'h str)>,
}

/// A binary little-endian PLY of coloured vertices and coloured edges, as MeshLab and Open3D
/// open it: `element vertex` (`float x y z`, `uchar red green blue`) and `element edge`
/// (`int vertex1 vertex2`, `uchar red green blue`), with `comment` as a header comment
/// line (when not empty). Coordinates are written as f32, what every viewer reads.
///
/// # Errors
/// [`PreprocessError::Cloud`] when there are more than `i32::MAX` vertices (edges index
/// them with `int`) or an edge names a vertex that is not there.
pub fn write_coloured_ply(
    comment: &str,
    vertices: &[([f64; 3], [u8; 3])],
    edges: &[([usize; 2], [u8; 3])],
) -> Result<Vec<u8>, PreprocessError> {
    if i32::try_from(vertices.len()).is_err() {
        return Err(bad("ply", "more vertices than an int edge index can name"));
    }
    if let Some(k) = edges
        .iter()
        .position(|(e, _)| e.iter().any(|&v| v >= vertices.len()))
    {
        return Err(bad(
            "ply",
            std::format!(
                "edge {k} names a vertex past the {} written",
                vertices.len()
            ),
        ));
    }
    let comment = if comment.is_empty() {
        std::string::String::new()
    } else {
        std::format!("comment {comment}\n")
    };
    let header = std::format!(
        "ply\nformat binary_little_endian 1.0\n{comment}\
         element vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element edge {}\n\
         property int vertex1\nproperty int vertex2\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         end_header\n",
        vertices.len(),
        edges.len(),
    );
    let mut out = Vec::with_capacity(header.len() + 15 * vertices.len() + 11 * edges.len());
    out.extend_from_slice(header.as_bytes());
    for (p, colour) in vertices {
        for v in p {
            // f32 on purpose: the format viewers read.
            out.extend_from_slice(&(*v as f32).to_le_bytes());
        }
        out.extend_from_slice(colour);
    }
    for ([a, b], colour) in edges {
        // Below the vertex count, which fits in i32 (checked above).
        for v in [a, b] {
            out.extend_from_slice(&(*v as i32).to_le_bytes());
        }
        out.extend_from_slice(colour);
    }
    Ok(out)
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
    let (header, body) = split_header(bytes)?;
    let (format, elements) = parse_header(header)?;
    let at = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| err("no vertex element"))?;
    let (before, vertex) = (&elements[..at], &elements[at]);
    if vertex.props.iter().any(|p| p.0.is_none()) {
        return Err(err("list property on vertex"));
    }
    let xyz = xyz_properties(vertex)?;
    match format {
        PlyFormat::Ascii => read_ascii_body(body, before, vertex.count, xyz),
        PlyFormat::Binary { big_endian } => read_binary_body(body, before, vertex, xyz, big_endian),
    }
}

/// The header text before `end_header`, and the body after its newline (`\n` or `\r\n`).
fn split_header(bytes: &[u8]) -> Result<(&str, &[u8]), PreprocessError> {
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
    Ok((header, body))
}

/// The `ply` magic, the `format` line and the elements in file order; other lines
/// (`comment`, `obj_info`, …) are skipped.
fn parse_header(header: &str) -> Result<(PlyFormat, Vec<PlyElement<'_>>), PreprocessError> {
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(err("no ply magic"));
    }
    let mut format = None;
    let mut elements: Vec<PlyElement<'_>> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words[..] {
            ["format", "ascii", _] => format = Some(PlyFormat::Ascii),
            ["format", "binary_little_endian", _] => {
                format = Some(PlyFormat::Binary { big_endian: false });
            }
            ["format", "binary_big_endian", _] => {
                format = Some(PlyFormat::Binary { big_endian: true });
            }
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
    Ok((format, elements))
}

/// Where `x`, `y` and `z` sit among the vertex properties; each must be float or double.
fn xyz_properties(vertex: &PlyElement<'_>) -> Result<[usize; 3], PreprocessError> {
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
    Ok(index)
}

/// An ASCII body: one non-blank line per row, the rows of the `before` elements skipped,
/// then `n` vertex rows whose columns `xyz` are parsed.
fn read_ascii_body(
    body: &[u8],
    before: &[PlyElement<'_>],
    n: usize,
    xyz: [usize; 3],
) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let mut points = Vec::with_capacity(n.min(1 << 20));
    let text = core::str::from_utf8(body).map_err(|_| err("body not UTF-8"))?;
    let mut rows = text.lines().filter(|l| !l.trim().is_empty());
    let skip = before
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
        for (v, &i) in p.iter_mut().zip(&xyz) {
            *v = row
                .get(i)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| err("bad vertex row"))?;
        }
        points.push(p);
    }
    Ok(points)
}

/// Bytes of one binary row of `e`; a list property has no fixed size, so an element
/// holding one cannot be skipped.
fn row_size(e: &PlyElement<'_>) -> Result<usize, PreprocessError> {
    e.props.iter().try_fold(0usize, |sum, p| {
        // Sizes are at most 8, but a header may list any number of properties.
        p.0.map(|s| sum.saturating_add(s)).ok_or_else(|| {
            err(&std::format!(
                "element {} has a list property and precedes the vertices in a binary file",
                e.name
            ))
        })
    })
}

/// A binary body: the rows of the `before` elements skipped by size, then the vertex rows
/// with `xyz` decoded as f32 or f64 in the file's byte order.
fn read_binary_body(
    body: &[u8],
    before: &[PlyElement<'_>],
    vertex: &PlyElement<'_>,
    xyz: [usize; 3],
    big_endian: bool,
) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let n = vertex.count;
    let mut points = Vec::with_capacity(n.min(1 << 20));
    let mut start = 0usize;
    for e in before {
        start = e
            .count
            .checked_mul(row_size(e)?)
            .and_then(|len| start.checked_add(len))
            .ok_or_else(|| err("element sizes overflow"))?;
    }
    let stride = row_size(vertex)?;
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
        for (v, &i) in p.iter_mut().zip(&xyz) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coloured_ply_reads_back_and_checks_its_edges() {
        let vertices = [([0.5, -1.0, 2.0], [1, 2, 3]), ([4.0, 5.0, 6.25], [7, 8, 9])];
        let edges = [([0, 1], [10, 11, 12])];
        let bytes = write_coloured_ply("two points", &vertices, &edges).unwrap();
        let header_end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        let header = core::str::from_utf8(&bytes[..header_end]).unwrap();
        assert!(
            header.contains("comment two points\nelement vertex 2\n"),
            "{header}"
        );
        assert!(header.contains("element edge 1\n"), "{header}");
        assert_eq!(bytes.len(), header_end + 2 * 15 + 11);
        let points = read_ply(&bytes).unwrap();
        assert_eq!(points, vec![[0.5, -1.0, 2.0], [4.0, 5.0, 6.25]]);
        assert_eq!(bytes[header_end + 12..header_end + 15], [1, 2, 3]);
        assert_eq!(
            bytes[header_end + 30..],
            [0, 0, 0, 0, 1, 0, 0, 0, 10, 11, 12]
        );
        let dangling = write_coloured_ply("", &vertices, &[([0, 2], [0; 3])]);
        assert!(dangling.unwrap_err().to_string().contains("edge 0"));
    }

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
}
