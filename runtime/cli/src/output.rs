//! Match tables as JSON, CSV and NPY (`--format`): the columns of a [`MatchSet`] here, the
//! CSV and NPY formats in `unicorrn_model` ([`write_csv`], [`write_npy_f64`]), where their
//! readers are.
//!
//! One row per kept match, always in the same column order: the query's index in the
//! caller's query list, the query's coordinates (2 pixels or 3 metric), the match's
//! coordinates (2 or 3), and the raw confidence. Coordinates are the user's own units
//! ([`MatchSet`] holds them de-normalised already).
//!
//! Floats are written so that they parse back to the same value: coordinates with Rust's
//! shortest round-trip form of the f64; the confidence (an f32) as its shortest f32
//! decimal in JSON and CSV, and widened exactly to f64 in NPY.

use core::fmt;
use core::iter::once;

use serde_json::{Map, Value};
use unicorrn_model::{CsvValue, PreprocessError, write_csv, write_npy_f64};
use unicorrn_pipeline::{Coords, MatchSet};

/// A match table that could not be written.
#[derive(Clone, Debug, PartialEq)]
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
    /// The format writer refused the table.
    Format(PreprocessError),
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
            Self::Format(e) => write!(f, "cannot write the match table: {e}"),
        }
    }
}

impl core::error::Error for OutputError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Format(e) => Some(e),
            Self::Lengths { .. } => None,
        }
    }
}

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

/// The values of one row, in [`column_names`] order: index, query, match, confidence.
fn row_values<'a>(
    (index, query, matched, confidence): (usize, &'a [f64], &'a [f64], f32),
) -> impl Iterator<Item = CsvValue> + 'a {
    once(CsvValue::Count(index))
        .chain(query.iter().chain(matched).map(|&v| CsvValue::F64(v)))
        .chain(once(CsvValue::F32(confidence)))
}

/// A row value as NPY stores it: f64, the confidence widened exactly, the index exact up
/// to 2⁵³.
fn as_f64(v: CsvValue) -> f64 {
    match v {
        CsvValue::Count(i) => i as f64,
        CsvValue::F64(v) => v,
        CsvValue::F32(v) => f64::from(v),
    }
}

/// The matches as CSV: a header of [`column_names`], then one row per match, `\n`-ended.
/// Non-finite values are written `NaN`, `inf`, `-inf` (numpy and Python read them).
///
/// # Errors
/// [`OutputError::Lengths`] when the set's columns disagree.
pub fn to_csv(set: &MatchSet) -> Result<String, OutputError> {
    check_lengths(set)?;
    Ok(write_csv(&column_names(set), rows(set).map(row_values)))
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
    let values: Vec<f64> = rows(set).flat_map(row_values).map(as_f64).collect();
    write_npy_f64(set.len(), columns, &values).map_err(OutputError::Format)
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

    /// The shape and data, read back by the workspace's one NPY reader (written apart from
    /// the writer, and tested on hand-made files).
    fn parse_npy(bytes: &[u8]) -> ((usize, usize), Vec<f64>) {
        let len = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
        assert_eq!((10 + len) % 64, 0, "data aligned to 64 bytes");
        let array = unicorrn_model::parse_npy(bytes).unwrap();
        assert_eq!(array.dtype, unicorrn_model::NpyDtype::F8);
        let &[rows, cols] = array.shape.as_slice() else {
            panic!("shape {:?}", array.shape)
        };
        ((rows, cols), array.values_f64())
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
