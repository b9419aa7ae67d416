//! PCD v0.7 (PCL's format): the header lines up to `DATA`, checked against each other, the
//! place of `x y z` among the fields, then an ASCII or binary body.

use std::string::{String, ToString};
use std::vec::Vec;

use super::{PreprocessError, bad};

fn err(problem: String) -> PreprocessError {
    bad("pcd", problem)
}

/// The header as written, before its lines are checked against each other.
struct PcdHeader<'a> {
    fields: Vec<&'a str>,
    sizes: Vec<usize>,
    kinds: Vec<&'a str>,
    /// `None` when there is no `COUNT` line (1 each).
    counts: Option<Vec<usize>>,
    width: Option<usize>,
    height: Option<usize>,
    points: Option<usize>,
    /// The `DATA` value, lower-cased (empty when the line has none).
    data: String,
}

/// One PCD field: its name, byte size, type letter (`F`, `I`, `U`) and element count.
struct PcdField<'a> {
    name: &'a str,
    size: usize,
    kind: &'a str,
    count: usize,
}

/// What the checked header says the body holds: the fields of a row, the number of points,
/// and where the coordinates sit in a row.
struct Rows<'a> {
    fields: Vec<PcdField<'a>>,
    points: usize,
    xyz: Coordinates,
}

/// Where `x`, `y` and `z` sit in a row.
struct Coordinates {
    /// Offset in values, for ASCII rows.
    value_at: [usize; 3],
    /// Offset in bytes, for binary rows.
    byte_at: [usize; 3],
    /// Size in bytes: 4 or 8.
    size_of: [usize; 3],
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
    let (header, body) = parse_header(bytes)?;
    let (fields, points) = check_header(&header)?;
    let xyz = locate_coordinates(&fields)?;
    let rows = Rows {
        fields,
        points,
        xyz,
    };
    // `DATA` is judged last, so a bad header or field is named before an unsupported body.
    let mut cloud = match header.data.as_str() {
        "ascii" => read_ascii_body(body, &rows)?,
        "binary" => read_binary_body(body, &rows)?,
        "binary_compressed" => {
            return Err(err(
                "DATA binary_compressed is not supported: convert it with \
                 `pcl_convert_pcd_ascii_binary in.pcd out.pcd 1` (binary) or `0` (ascii)"
                    .to_string(),
            ));
        }
        other => return Err(err(std::format!("DATA {other:?} is not ascii or binary"))),
    };
    cloud.retain(|p| !p.iter().any(|v| v.is_nan()));
    Ok(cloud)
}

/// The header lines, up to and including `DATA`; the body starts right after its newline.
/// Comments (`#`) and blank lines are skipped, keys are case-insensitive, and unknown keys
/// are not errors (as in PCL).
fn parse_header(bytes: &[u8]) -> Result<(PcdHeader<'_>, &[u8]), PreprocessError> {
    let mut header = PcdHeader {
        fields: Vec::new(),
        sizes: Vec::new(),
        kinds: Vec::new(),
        counts: None,
        width: None,
        height: None,
        points: None,
        data: String::new(),
    };
    let mut rest = bytes;
    let mut line_no = 0;
    loop {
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
        match key.to_ascii_uppercase().as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => header.fields = values.clone(),
            "SIZE" => header.sizes = counts_of("SIZE", &values)?,
            "TYPE" => header.kinds = values.clone(),
            "COUNT" => header.counts = Some(counts_of("COUNT", &values)?),
            "WIDTH" => header.width = Some(count_of("WIDTH", &values, line_no)?),
            "HEIGHT" => header.height = Some(count_of("HEIGHT", &values, line_no)?),
            "POINTS" => header.points = Some(count_of("POINTS", &values, line_no)?),
            "DATA" => {
                header.data = values
                    .first()
                    .map(|v| v.to_ascii_lowercase())
                    .unwrap_or_default();
                return Ok((header, rest));
            }
            // As PCL: other keys are not errors.
            _ => {}
        }
    }
}

/// The single count of a `WIDTH`, `HEIGHT` or `POINTS` line.
fn count_of(what: &str, values: &[&str], line_no: usize) -> Result<usize, PreprocessError> {
    match values[..] {
        [v] => v
            .parse()
            .map_err(|_| err(std::format!("{what} {v:?} is not a count"))),
        _ => Err(err(std::format!("{what} needs one value, line {line_no}"))),
    }
}

/// The counts of a `SIZE` or `COUNT` line, one per field.
fn counts_of(what: &str, values: &[&str]) -> Result<Vec<usize>, PreprocessError> {
    values
        .iter()
        .map(|v| {
            v.parse()
                .map_err(|_| err(std::format!("{what} entry {v:?} is not a count")))
        })
        .collect()
}

/// The fields (one `SIZE`, `TYPE` and `COUNT` entry each) and the number of points
/// (`WIDTH · HEIGHT`, which `POINTS` must equal when given).
fn check_header<'a>(header: &PcdHeader<'a>) -> Result<(Vec<PcdField<'a>>, usize), PreprocessError> {
    let PcdHeader {
        fields,
        sizes,
        kinds,
        ..
    } = header;
    if fields.is_empty() {
        return Err(err("no FIELDS line".to_string()));
    }
    let counts = header
        .counts
        .clone()
        .unwrap_or_else(|| std::vec![1; fields.len()]);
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
    let (Some(width), Some(height)) = (header.width, header.height) else {
        return Err(err("WIDTH and HEIGHT are required".to_string()));
    };
    let n = width
        .checked_mul(height)
        .ok_or_else(|| err("WIDTH · HEIGHT overflows".to_string()))?;
    let n = match header.points {
        Some(p) if p != n => {
            return Err(err(std::format!(
                "POINTS {p} but WIDTH · HEIGHT is {width} · {height} = {n}"
            )));
        }
        _ => n,
    };
    let fields: Vec<PcdField<'a>> = fields
        .iter()
        .zip(sizes)
        .zip(kinds)
        .zip(&counts)
        .map(|(((&name, &size), &kind), &count)| PcdField {
            name,
            size,
            kind,
            count,
        })
        .collect();
    Ok((fields, n))
}

/// Finds `x`, `y` and `z` among the fields; each must be one `F` of size 4 or 8.
fn locate_coordinates(fields: &[PcdField<'_>]) -> Result<Coordinates, PreprocessError> {
    let mut xyz = Coordinates {
        value_at: [0; 3],
        byte_at: [0; 3],
        size_of: [0; 3],
    };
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
        xyz.value_at[k] = fields[..i]
            .iter()
            .try_fold(0usize, |sum, f| sum.checked_add(f.count))
            .ok_or_else(|| err(std::format!("the COUNTs before field {axis} overflow")))?;
        xyz.byte_at[k] = byte_offset(&fields[..i]).ok_or_else(|| {
            err(std::format!(
                "SIZE × COUNT of the fields before {axis} overflows"
            ))
        })?;
        xyz.size_of[k] = f.size;
    }
    Ok(xyz)
}

/// `DATA ascii`: one non-blank line of `Σ COUNT` values per point.
fn read_ascii_body(body: &[u8], rows: &Rows<'_>) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let (n, xyz) = (rows.points, &rows.xyz);
    let mut cloud = Vec::with_capacity(n.min(1 << 20));
    let per_row = rows
        .fields
        .iter()
        .try_fold(0usize, |sum, f| sum.checked_add(f.count))
        .ok_or_else(|| err("the sum of COUNT overflows".to_string()))?;
    let text = core::str::from_utf8(body).map_err(|_| err("body not UTF-8".to_string()))?;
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
        for (v, &at) in p.iter_mut().zip(&xyz.value_at) {
            *v = values[at].parse().map_err(|_| {
                err(std::format!(
                    "point {row}: {:?} is not a number",
                    values[at]
                ))
            })?;
        }
        cloud.push(p);
    }
    Ok(cloud)
}

/// `DATA binary`: `n` little-endian rows of `Σ SIZE · COUNT` bytes.
fn read_binary_body(body: &[u8], rows: &Rows<'_>) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let (n, xyz) = (rows.points, &rows.xyz);
    let mut cloud = Vec::with_capacity(n.min(1 << 20));
    let stride = byte_offset(&rows.fields)
        .ok_or_else(|| err("the row size (SIZE × COUNT summed) overflows".to_string()))?;
    let need = n
        .checked_mul(stride)
        .ok_or_else(|| err("POINTS · row size overflows".to_string()))?;
    if body.len() < need {
        return Err(err(std::format!(
            "truncated body: {} bytes where {n} points of {stride} bytes need {need}",
            body.len()
        )));
    }
    for row in body[..need].chunks_exact(stride.max(1)) {
        let mut p = [0.0; 3];
        for ((v, &at), &size) in p.iter_mut().zip(&xyz.byte_at).zip(&xyz.size_of) {
            // Sizes are 4 or 8 (checked in `locate_coordinates`).
            *v = match row[at..at + size] {
                [a, b, c, d] => f64::from(f32::from_le_bytes([a, b, c, d])),
                [a, b, c, d, e, f, g, h] => f64::from_le_bytes([a, b, c, d, e, f, g, h]),
                _ => f64::NAN,
            };
        }
        cloud.push(p);
    }
    Ok(cloud)
}

/// Bytes of `fields` in one binary row (`Σ SIZE · COUNT`), `None` when it overflows.
fn byte_offset(fields: &[PcdField<'_>]) -> Option<usize> {
    fields.iter().try_fold(0usize, |sum, f| {
        f.size.checked_mul(f.count).and_then(|b| sum.checked_add(b))
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    const FIELDS: &str =
        "FIELDS intensity x y z rgb\nSIZE 2 4 8 4 4\nTYPE U F F F F\nCOUNT 1 1 1 1 1\n";

    /// A PCD with `intensity` (u16) before and a packed `rgb` after the coordinates, and a
    /// double-precision y (also written by `read_cloud_file`'s test).
    pub(crate) fn pcd(data: &str, width: usize, height: usize, body: &[u8]) -> Vec<u8> {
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
}
