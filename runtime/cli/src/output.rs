//! Match tables as JSON, CSV and NPY (`--format`).
//!
//! One row per kept match, always in the same column order: the query's index in the
//! caller's query list, the query's coordinates (2 pixels or 3 metric), the match's
//! coordinates (2 or 3), and the raw confidence. Coordinates are the user's own units
//! ([`MatchSet`] holds them de-normalised already).
//!
//! Floats are written so that they parse back to the same value: coordinates with Rust's
//! shortest round-trip form of the f64; the confidence (an f32) as its shortest f32
//! decimal in JSON and CSV, and widened exactly to f64 in NPY.

use core::fmt::{self, Write as _};

use serde_json::{Map, Value};
use unicorrn_pipeline::{Coords, MatchSet};

/// A match table that could not be written.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum OutputError {
    /// The columns of a [`MatchSet`] disagree in length.
    Lengths {
        /// `queries.len()`.
        queries: usize,
        /// `matches.len()`.
        matches: usize,
        /// `confidence.len()`.
        confidence: usize,
        /// `index.len()`.
        index: usize,
    },
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Lengths {
                queries,
                matches,
                confidence,
                index,
            } => write!(
                f,
                "match set columns disagree: {queries} queries, {matches} matches, \
                 {confidence} confidences, {index} indices"
            ),
        }
    }
}

impl core::error::Error for OutputError {}

/// Checks that every column of `set` has one entry per match.
///
/// # Errors
/// [`OutputError::Lengths`] with all four lengths.
pub fn check_lengths(set: &MatchSet) -> Result<(), OutputError> {
    let n = set.confidence.len();
    if set.queries.len() == n && set.matches.len() == n && set.index.len() == n {
        Ok(())
    } else {
        Err(OutputError::Lengths {
            queries: set.queries.len(),
            matches: set.matches.len(),
            confidence: n,
            index: set.index.len(),
        })
    }
}

/// The rows of a checked set: `(index, query, match, confidence)`.
fn rows(set: &MatchSet) -> impl Iterator<Item = (usize, &[f64], &[f64], f32)> {
    (0..set.len()).filter_map(|i| {
        Some((
            *set.index.get(i)?,
            set.queries.get(i)?,
            set.matches.get(i)?,
            *set.confidence.get(i)?,
        ))
    })
}

/// The f64 nearest the shortest decimal of `c`: prints as `3.8` rather than
/// `3.799999952316284`, and still parses back to `c` as an f32.
fn short_f64(c: f32) -> f64 {
    c.to_string().parse().unwrap_or(f64::from(c))
}

/// The matches as a JSON array of `{"index", "query", "match", "confidence"}` objects.
///
/// The objects are built in that key order, but serde_json here keeps object keys sorted
/// (its `preserve_order` feature is off), so serialised text lists them alphabetically;
/// JSON objects are unordered, and readers look keys up by name. Non-finite numbers
/// become `null`, as JSON has no NaN.
///
/// # Errors
/// [`OutputError::Lengths`] when the set's columns disagree.
pub fn matches_json(set: &MatchSet) -> Result<Value, OutputError> {
    check_lengths(set)?;
    let coords = |c: &[f64]| Value::Array(c.iter().map(|&v| Value::from(v)).collect());
    Ok(Value::Array(
        rows(set)
            .map(|(index, query, matched, confidence)| {
                let mut object = Map::new();
                object.insert("index".into(), Value::from(index));
                object.insert("query".into(), coords(query));
                object.insert("match".into(), coords(matched));
                object.insert("confidence".into(), Value::from(short_f64(confidence)));
                Value::Object(object)
            })
            .collect(),
    ))
}

/// Column names of one side: `{side}_x, {side}_y[, {side}_z]`.
fn side_columns(side: &str, coords: &Coords) -> Vec<String> {
    ["x", "y", "z"][..coords.dim()]
        .iter()
        .map(|axis| format!("{side}_{axis}"))
        .collect()
}

/// The column names of [`to_csv`] and [`to_npy`], e.g.
/// `index, query_x, query_y, match_x, match_y, match_z, confidence` for image → cloud.
pub fn column_names(set: &MatchSet) -> Vec<String> {
    let mut names = vec!["index".to_owned()];
    names.extend(side_columns("query", &set.queries));
    names.extend(side_columns("match", &set.matches));
    names.push("confidence".to_owned());
    names
}

/// The matches as CSV: a header of [`column_names`], then one row per match, `\n`-ended.
/// Non-finite values are written `NaN`, `inf`, `-inf` (numpy and Python read them).
///
/// # Errors
/// [`OutputError::Lengths`] when the set's columns disagree.
pub fn to_csv(set: &MatchSet) -> Result<String, OutputError> {
    check_lengths(set)?;
    let mut out = column_names(set).join(",");
    out.push('\n');
    for (index, query, matched, confidence) in rows(set) {
        // Writing to a String cannot fail.
        let _ = write!(out, "{index}");
        for v in query.iter().chain(matched) {
            let _ = write!(out, ",{v}");
        }
        let _ = writeln!(out, ",{confidence}");
    }
    Ok(out)
}

/// The matches as an NPY v1.0 file: one little-endian f64 (`<f8`) C-order matrix of shape
/// `(M, 1 + dq + dm + 1)`, columns as [`column_names`]: index, the query's `dq` coordinates,
/// the match's `dm` coordinates, confidence. An empty set is shape `(0, K)` with the same K.
/// `numpy.load` reads it; indices are exact up to 2⁵³.
///
/// # Errors
/// [`OutputError::Lengths`] when the set's columns disagree.
pub fn to_npy(set: &MatchSet) -> Result<Vec<u8>, OutputError> {
    check_lengths(set)?;
    let columns = 1 + set.queries.dim() + set.matches.dim() + 1;
    let dict = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {columns}), }}",
        set.len()
    );
    // Magic (6) + version (2) + header length (2) + dict, space-padded and `\n`-ended so the
    // data starts on a 64-byte boundary, as numpy writes it.
    let unpadded = 10 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(10 + header_len + 8 * columns * set.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    // A few dozen bytes: the shape is at most two 20-digit numbers.
    let len = u16::try_from(header_len).expect("an NPY dict of two integers fits in u16");
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    for (index, query, matched, confidence) in rows(set) {
        // Exact for every index below 2⁵³.
        let index = index as f64;
        let values = core::iter::once(index)
            .chain(query.iter().copied())
            .chain(matched.iter().copied())
            .chain(core::iter::once(f64::from(confidence)));
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set_2d_3d() -> MatchSet {
        MatchSet {
            queries: Coords::Pixels(vec![[0.5, 1.25], [639.0, 0.1 + 0.2]]),
            matches: Coords::Points(vec![[-1.0e-9, 2.0, 3.5], [1.0 / 3.0, f64::NAN, 1e300]]),
            confidence: vec![3.8, 0.1],
            index: vec![0, 7],
        }
    }

    fn set_3d_2d() -> MatchSet {
        MatchSet {
            queries: Coords::Points(vec![[1.0, 2.0, 3.0]]),
            matches: Coords::Pixels(vec![[4.0, 5.0]]),
            confidence: vec![f32::MAX],
            index: vec![usize::from(u16::MAX)],
        }
    }

    fn empty(q: Coords, m: Coords) -> MatchSet {
        MatchSet {
            queries: q,
            matches: m,
            confidence: vec![],
            index: vec![],
        }
    }

    /// Every value of `set` in row order, as the NPY and CSV columns hold them.
    fn flat(set: &MatchSet) -> Vec<f64> {
        rows(set)
            .flat_map(|(i, q, m, c)| {
                let mut row = vec![i as f64];
                row.extend(q);
                row.extend(m);
                row.push(f64::from(c));
                row
            })
            .collect()
    }

    fn same(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// A reader written from the NPY spec, independent of the writer: the shape and data.
    fn parse_npy(bytes: &[u8]) -> ((usize, usize), Vec<f64>) {
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let len = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
        assert_eq!((10 + len) % 64, 0, "data aligned to 64 bytes");
        let header = core::str::from_utf8(&bytes[10..10 + len]).unwrap();
        assert!(header.ends_with('\n'));
        assert!(header.contains("'descr': '<f8'"));
        assert!(header.contains("'fortran_order': False"));
        let shape = header.split("'shape': (").nth(1).unwrap();
        let shape = shape.split(')').next().unwrap();
        let dims: Vec<usize> = shape
            .split(',')
            .map(|d| d.trim().parse().unwrap())
            .collect();
        let body = &bytes[10 + len..];
        assert_eq!(body.len(), 8 * dims[0] * dims[1]);
        let data = body
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        ((dims[0], dims[1]), data)
    }

    #[test]
    fn npy_round_trips_both_directions_and_empty_sets() {
        for set in [
            set_2d_3d(),
            set_3d_2d(),
            empty(Coords::Pixels(vec![]), Coords::Pixels(vec![])),
            empty(Coords::Points(vec![]), Coords::Pixels(vec![])),
        ] {
            let (shape, data) = parse_npy(&to_npy(&set).unwrap());
            let columns = 2 + set.queries.dim() + set.matches.dim();
            assert_eq!(shape, (set.len(), columns));
            assert_eq!(column_names(&set).len(), columns);
            assert!(same(&data, &flat(&set)), "{data:?}");
        }
    }

    #[test]
    fn csv_round_trips_to_the_same_bits() {
        for set in [set_2d_3d(), set_3d_2d()] {
            let csv = to_csv(&set).unwrap();
            let mut lines = csv.lines();
            assert_eq!(lines.next().unwrap(), column_names(&set).join(","));
            let mut parsed = Vec::new();
            for line in lines {
                let cells: Vec<&str> = line.split(',').collect();
                let (last, rest) = cells.split_last().unwrap();
                parsed.extend(rest.iter().map(|c| c.parse::<f64>().unwrap()));
                // The confidence column is an f32's shortest decimal.
                parsed.push(f64::from(last.parse::<f32>().unwrap()));
            }
            assert!(same(&parsed, &flat(&set)), "{csv}");
        }
        assert_eq!(
            to_csv(&empty(Coords::Pixels(vec![]), Coords::Points(vec![]))).unwrap(),
            "index,query_x,query_y,match_x,match_y,match_z,confidence\n"
        );
    }

    #[test]
    fn json_objects_hold_the_rows_and_null_for_nan() {
        let set = set_2d_3d();
        let json = matches_json(&set).unwrap();
        let rows = json.as_array().unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1]["index"], 7);
        assert_eq!(rows[0]["query"], serde_json::json!([0.5, 1.25]));
        assert_eq!(rows[1]["match"][0].as_f64().unwrap(), 1.0 / 3.0);
        assert!(rows[1]["match"][1].is_null());
        // Short decimal, same f32.
        let text = serde_json::to_string(&json).unwrap();
        assert!(text.contains("\"confidence\":3.8"), "{text}");
        assert_eq!(rows[0]["confidence"].as_f64().unwrap() as f32, 3.8f32);
        let parsed: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(parsed, json);
        let none = matches_json(&empty(Coords::Points(vec![]), Coords::Points(vec![]))).unwrap();
        assert_eq!(none, serde_json::json!([]));
    }

    #[test]
    fn short_decimal_confidence_parses_back_to_the_same_f32() {
        // A deterministic sweep over exponents and mantissas, subnormals included.
        let mut bits: u32 = 1;
        for _ in 0..20_000 {
            bits = bits.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let c = f32::from_bits(bits);
            if c.is_finite() {
                assert_eq!((short_f64(c) as f32).to_bits(), c.to_bits(), "{c:e}");
            }
        }
    }

    #[test]
    fn mismatched_columns_are_refused_by_name() {
        let mut set = set_2d_3d();
        set.index.pop();
        let want = OutputError::Lengths {
            queries: 2,
            matches: 2,
            confidence: 2,
            index: 1,
        };
        assert_eq!(to_csv(&set), Err(want.clone()));
        assert_eq!(to_npy(&set), Err(want.clone()));
        assert_eq!(matches_json(&set), Err(want));
    }
}
