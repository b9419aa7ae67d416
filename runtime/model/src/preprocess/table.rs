//! Tables of numbers, read and written in one place: query files (text or NPY, the command
//! line's `--queries`), correspondence CSVs (`unicorrn solve`) and match tables written as
//! CSV (`--format csv`; NPY is [`write_npy_f64`](super::write_npy_f64)).
//!
//! Both text readers skip blank lines and `#` comments and take one header line; they
//! differ in what separates the fields: a query file takes `,` or spaces, a correspondence
//! CSV only `,` (and says so when a line uses another separator).

use core::fmt::{self, Write as _};
use std::string::String;
use std::vec::Vec;

use super::{PreprocessError, parse_npy};

/// A query table: values row-major, the column count, and whether every value was written
/// as an integer (text) or stored in an integer dtype (NPY).
#[derive(Clone, Debug, PartialEq)]
pub struct QueryTable {
    /// The values, row-major.
    pub values: Vec<f64>,
    /// Values per row.
    pub cols: usize,
    /// Whether every value is an integer.
    pub integer: bool,
}

fn table(problem: impl Into<String>) -> PreprocessError {
    PreprocessError::Table {
        problem: problem.into(),
    }
}

/// A query file's bytes: an NPY `(N, d)` or `(1, N, d)` array of f4/f8/i4/i8 (read by
/// [`parse_npy`]), or UTF-8 text of one row per line, fields separated by `,` or spaces,
/// with an optional header line.
///
/// # Errors
/// [`PreprocessError::Table`] naming the line (or the byte that is not UTF-8, or the NPY
/// shape); [`PreprocessError::Cloud`] (format `"npy"`) for a malformed NPY file.
pub fn parse_query_table(bytes: &[u8]) -> Result<QueryTable, PreprocessError> {
    if bytes.starts_with(b"\x93NUMPY") {
        return npy_table(bytes);
    }
    let text = core::str::from_utf8(bytes).map_err(|e| {
        table(std::format!(
            "neither NPY nor UTF-8 text (byte {} is not part of a UTF-8 character)",
            e.valid_up_to()
        ))
    })?;
    text_table(text)
}

/// The part of a line before its `#` comment, trimmed.
fn content(line: &str) -> &str {
    line.split('#').next().unwrap_or("").trim()
}

fn text_table(text: &str) -> Result<QueryTable, PreprocessError> {
    let mut values = Vec::new();
    let mut cols = None;
    let mut integer = true;
    let mut seen_content = false;
    for (n, line) in text.lines().enumerate() {
        let line = content(line);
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
            return Err(table(std::format!(
                "line {}: not numbers: `{line}`{}",
                n + 1,
                separator_hint(line)
            )));
        };
        match cols {
            None => cols = Some(row.len()),
            Some(c) if c != row.len() => {
                return Err(table(std::format!(
                    "line {}: {} values where earlier rows have {c}",
                    n + 1,
                    row.len()
                )));
            }
            _ => {}
        }
        integer &= fields.iter().all(|f| f.parse::<i64>().is_ok());
        values.extend(row);
    }
    let cols = cols.ok_or_else(|| table("no query rows"))?;
    Ok(QueryTable {
        values,
        cols,
        integer,
    })
}

/// A hint for a line that does not parse because of its separator (`;`, `|`; tabs are fine).
fn separator_hint(line: &str) -> &'static str {
    if line.contains(';') {
        " (fields are separated by `,` or spaces; this line uses `;`)"
    } else if line.contains('|') {
        " (fields are separated by `,` or spaces; this line uses `|`)"
    } else {
        ""
    }
}

fn npy_table(bytes: &[u8]) -> Result<QueryTable, PreprocessError> {
    let array = parse_npy(bytes)?;
    let cols = match array.shape[..] {
        [_, d] | [1, _, d] => d,
        ref other => {
            return Err(table(std::format!(
                "npy: shape {other:?}: expected (N, d) or (1, N, d)"
            )));
        }
    };
    Ok(QueryTable {
        values: array.values_f64(),
        cols,
        integer: array.dtype.is_integer(),
    })
}

/// A correspondence CSV: rows of `cols` comma-separated finite numbers; one optional header
/// line (the first line that is not blank or a comment and does not start like a number).
///
/// # Errors
/// [`PreprocessError::Table`] naming the line, the value and the problem (another
/// separator, a non-number, the wrong count, NaN or an infinity), or saying that the text
/// holds no rows.
pub fn parse_csv_rows(text: &str, cols: usize) -> Result<Vec<Vec<f64>>, PreprocessError> {
    let mut rows = Vec::new();
    let mut first = true;
    for (n, line) in text.lines().enumerate() {
        let line = content(line);
        if line.is_empty() {
            continue;
        }
        let header_allowed = core::mem::replace(&mut first, false);
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        match parsed {
            Ok(row) if row.len() == cols => {
                if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                    return Err(table(std::format!(
                        "line {}: {v} is not a finite number",
                        n + 1
                    )));
                }
                rows.push(row);
            }
            Ok(row) => {
                return Err(table(std::format!(
                    "line {}: {} values, expected {cols}",
                    n + 1,
                    row.len()
                )));
            }
            Err(_) if header_allowed && !looks_numeric(line) => {} // the header
            Err(_) => {
                let hint = [';', '\t', ' ']
                    .into_iter()
                    .find(|c| fields.len() == 1 && line.contains(*c))
                    .map_or(String::new(), |c| {
                        std::format!(" (separated by {c:?}? the separator is a comma)")
                    });
                return Err(table(std::format!(
                    "line {}: not {cols} numbers: `{line}`{hint}",
                    n + 1
                )));
            }
        }
    }
    if rows.is_empty() {
        return Err(table(std::format!(
            "no rows of {cols} comma-separated numbers"
        )));
    }
    Ok(rows)
}

/// Whether a line starts like a number (so it is data, not a header of names).
fn looks_numeric(line: &str) -> bool {
    line.starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '.'))
}

/// One value of a CSV row, written so that it parses back to the same value: a count as
/// an integer, an f64 or an f32 in Rust's shortest round-trip form of its own type.
/// Non-finite values are written `NaN`, `inf`, `-inf` (numpy and Python read them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CsvValue {
    /// An index or a count.
    Count(usize),
    /// A double.
    F64(f64),
    /// A single (its own shortest decimal, not the f64's).
    F32(f32),
}

impl fmt::Display for CsvValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Count(v) => v.fmt(f),
            Self::F64(v) => v.fmt(f),
            Self::F32(v) => v.fmt(f),
        }
    }
}

/// CSV text: the `columns` as a header line, then one line per row, fields joined by `,`,
/// every line `\n`-ended. Names and values are written as given (no quoting: the callers'
/// names hold no comma).
pub fn write_csv<R>(columns: &[String], rows: impl IntoIterator<Item = R>) -> String
where
    R: IntoIterator<Item = CsvValue>,
{
    let mut out = columns.join(",");
    out.push('\n');
    for row in rows {
        for (i, v) in row.into_iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            // Writing to a String cannot fail.
            let _ = write!(out, "{sep}{v}");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(r: Result<impl fmt::Debug, PreprocessError>) -> String {
        match r {
            Err(e) => e.to_string(),
            Ok(v) => panic!("accepted: {v:?}"),
        }
    }

    fn text(t: &str) -> Result<QueryTable, PreprocessError> {
        parse_query_table(t.as_bytes())
    }

    #[test]
    fn query_tables_detect_integers_headers_and_ragged_rows() {
        let t = text("x,y\n1,2\n3 4\n").unwrap();
        assert_eq!(
            (t.values, t.cols, t.integer),
            (vec![1.0, 2.0, 3.0, 4.0], 2, true)
        );
        let t = text("1.5,2\n").unwrap();
        assert_eq!((t.cols, t.integer), (2, false));
        assert!(problem(text("1,2\n3\n")).contains("line 2"));
        assert!(problem(text("1,2\nx,y\n")).contains("line 2"));
        assert_eq!(problem(text("")), "no query rows");
        assert!(problem(parse_query_table(b"1,2\n\xff")).contains("byte 4"));
    }

    #[test]
    fn npy_query_tables_read_shapes_and_dtypes() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let mut h = "{'descr': '<i4', 'fortran_order': False, 'shape': (1, 2, 2), }".to_owned();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        b.extend((h.len() as u16).to_le_bytes());
        b.extend(h.as_bytes());
        for v in [1i32, 2, 3, 4] {
            b.extend(v.to_le_bytes());
        }
        let t = parse_query_table(&b).unwrap();
        assert_eq!(
            (t.values, t.cols, t.integer),
            (vec![1.0, 2.0, 3.0, 4.0], 2, true)
        );
        b.pop();
        assert!(problem(parse_query_table(&b)).contains("bytes"));
        // The preamble alone: truncated, not a panic.
        let e = problem(parse_query_table(b"\x93NUMPY\x01"));
        assert!(e.contains("truncated at byte 7"), "{e}");
        let flat = super::super::write_npy_f64(1, 4, &[1.0; 4]).unwrap();
        let mut three = flat.clone();
        let at = three.windows(6).position(|w| w == b"(1, 4)").unwrap();
        three[at..at + 6].copy_from_slice(b"(4,)  ");
        assert!(problem(parse_query_table(&three)).contains("expected (N, d)"));
    }

    #[test]
    fn a_semicolon_separated_query_line_is_named() {
        let e = problem(text("1;2\n3;4\n"));
        assert!(e.contains("line 2") && e.contains("`;`"), "{e}");
    }

    fn rows(t: &str, cols: usize) -> Result<Vec<Vec<f64>>, String> {
        parse_csv_rows(t, cols).map_err(|e| e.to_string())
    }

    #[test]
    fn csv_rows_skip_the_header_and_name_bad_lines() {
        assert_eq!(
            rows("u,v,X,Y,Z\n1,2,3,4,5\n# c\n\n", 5).unwrap(),
            vec![vec![1.0, 2.0, 3.0, 4.0, 5.0]]
        );
        assert!(rows("1,2,3\n", 4).unwrap_err().contains("line 1"));
        assert!(
            rows("1,2,3,4\n1,x,3,4\n", 4)
                .unwrap_err()
                .contains("line 2")
        );
    }

    #[test]
    fn other_csv_separators_and_empty_files_are_named() {
        // Used to read as a header and then nothing: "need at least 3 correspondences, got 0".
        let e = rows("1;2;3;4\n5;6;7;8\n", 4).unwrap_err();
        assert!(e.contains("line 1") && e.contains("';'"), "{e}");
        let e = rows("u1;v1;u2;v2\n1;2;3;4\n", 4).unwrap_err();
        assert!(e.contains("line 2") && e.contains("';'"), "{e}");
        let e = rows("1\t2\t3\t4\n", 4).unwrap_err();
        assert!(e.contains("'\\t'"), "{e}");
        assert!(
            rows("# only a comment\n", 4)
                .unwrap_err()
                .contains("no rows")
        );
        assert!(rows("a,b,c,d\n", 4).unwrap_err().contains("no rows"));
        let e = rows("1,2,3,nan\n", 4).unwrap_err();
        assert!(e.contains("line 1") && e.contains("NaN"), "{e}");
        // A second header-like line is an error, not a skipped header.
        assert!(
            rows("a,b,c,d\nx,y,z,w\n1,2,3,4\n", 4)
                .unwrap_err()
                .contains("line 2")
        );
    }

    #[test]
    fn csv_is_written_in_shortest_round_trip_form() {
        let columns = ["index".to_owned(), "x".to_owned(), "c".to_owned()];
        let csv = write_csv(
            &columns,
            [
                [
                    CsvValue::Count(7),
                    CsvValue::F64(0.1 + 0.2),
                    CsvValue::F32(3.8),
                ],
                [
                    CsvValue::Count(0),
                    CsvValue::F64(f64::NAN),
                    CsvValue::F32(f32::NEG_INFINITY),
                ],
            ],
        );
        assert_eq!(csv, "index,x,c\n7,0.30000000000000004,3.8\n0,NaN,-inf\n");
        let none: [[CsvValue; 0]; 0] = [];
        assert_eq!(write_csv(&columns, none), "index,x,c\n");
    }
}
