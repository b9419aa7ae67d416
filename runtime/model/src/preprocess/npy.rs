//! The one NPY reader and writer of the workspace. Reading: the header (magic, version, a
//! Python dict with `descr`, `fortran_order`, `shape`) checked field by field, every size
//! from it computed with checked arithmetic, and the body borrowed, not copied. Writing:
//! f64 matrices as numpy writes them ([`write_npy_f64`]).

use std::string::String;
use std::vec::Vec;

use super::PreprocessError;

/// The element types read: little-endian f32, f64, i32 and i64.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NpyDtype {
    /// `<f4`.
    F4,
    /// `<f8`.
    F8,
    /// `<i4`.
    I4,
    /// `<i8`.
    I8,
}

impl NpyDtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Self::F4 | Self::I4 => 4,
            Self::F8 | Self::I8 => 8,
        }
    }

    /// Whether the elements are integers.
    pub fn is_integer(self) -> bool {
        matches!(self, Self::I4 | Self::I8)
    }

    /// The NumPy name (`<f4`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::F4 => "<f4",
            Self::F8 => "<f8",
            Self::I4 => "<i4",
            Self::I8 => "<i8",
        }
    }
}

/// A checked NPY array: its shape, element type and body (exactly `shape · size` bytes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NpyArray<'a> {
    /// The shape, C order.
    pub shape: Vec<usize>,
    /// The element type.
    pub dtype: NpyDtype,
    /// The body, row-major.
    pub data: &'a [u8],
}

impl NpyArray<'_> {
    /// Every element as f64, row-major (i64 beyond 2⁵³ rounds).
    pub fn values_f64(&self) -> Vec<f64> {
        let size = self.dtype.size();
        self.data
            .chunks_exact(size)
            .map(|c| {
                let mut b = [0u8; 8];
                b[..size].copy_from_slice(c);
                let b4 = [b[0], b[1], b[2], b[3]];
                match self.dtype {
                    NpyDtype::F4 => f64::from(f32::from_le_bytes(b4)),
                    NpyDtype::F8 => f64::from_le_bytes(b),
                    NpyDtype::I4 => f64::from(i32::from_le_bytes(b4)),
                    NpyDtype::I8 => i64::from_le_bytes(b) as f64,
                }
            })
            .collect()
    }
}

const MAGIC: &[u8] = b"\x93NUMPY";

fn bad(problem: impl Into<String>) -> PreprocessError {
    PreprocessError::Cloud {
        format: "npy",
        problem: problem.into(),
    }
}

/// Parses an NPY file (versions 1, 2 and 3).
///
/// # Errors
/// [`PreprocessError::Cloud`] (format `"npy"`) naming the field at fault: a missing magic,
/// a file truncated inside the preamble or header (with the byte where it stops), a header
/// that is not a Python dict, a dtype other than `<f4 <f8 <i4 <i8` (a big-endian one says
/// so), Fortran order, a malformed or overflowing shape, or a body whose length is not
/// what the shape needs.
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray<'_>, PreprocessError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        if MAGIC.starts_with(bytes) {
            return Err(bad(std::format!(
                "truncated at byte {}: the NUMPY magic alone needs 6 bytes",
                bytes.len()
            )));
        }
        return Err(bad("no NUMPY magic (\\x93NUMPY) at the start of the file"));
    }
    let truncated = |what: &str, need: usize| {
        bad(std::format!(
            "truncated at byte {}: the {what} needs {need} bytes",
            bytes.len()
        ))
    };
    let major = *bytes.get(6).ok_or_else(|| truncated("version", 8))?;
    let (len, start): (usize, usize) = match major {
        1 => {
            let b = bytes
                .get(8..10)
                .ok_or_else(|| truncated("header length", 10))?;
            (usize::from(u16::from_le_bytes([b[0], b[1]])), 10)
        }
        2 | 3 => {
            let b = bytes
                .get(8..12)
                .ok_or_else(|| truncated("header length", 12))?;
            let len = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            (
                usize::try_from(len).map_err(|_| bad("header length overflows"))?,
                12,
            )
        }
        v => return Err(bad(std::format!("version {v} is not 1, 2 or 3"))),
    };
    let end = start
        .checked_add(len)
        .ok_or_else(|| bad("header length overflows"))?;
    let header = bytes
        .get(start..end)
        .ok_or_else(|| truncated(&std::format!("{len}-byte header"), end))?;
    let header = core::str::from_utf8(header).map_err(|e| {
        bad(std::format!(
            "the header is not text (byte {} of the file)",
            start + e.valid_up_to()
        ))
    })?;
    let dict = header.trim();
    if !(dict.starts_with('{') && dict.ends_with('}')) {
        return Err(bad(std::format!(
            "the header is not a Python dict: `{}`",
            clip(dict)
        )));
    }
    let descr = quoted(field(dict, "descr")?).ok_or_else(|| {
        bad(std::format!(
            "the header's `descr` is not a quoted string: `{}`",
            clip(dict)
        ))
    })?;
    let dtype = match descr {
        "<f4" => NpyDtype::F4,
        "<f8" => NpyDtype::F8,
        "<i4" => NpyDtype::I4,
        "<i8" => NpyDtype::I8,
        d if d.starts_with('>') => {
            let little = d.replacen('>', "<", 1);
            return Err(bad(std::format!(
                "dtype `{d}` is big-endian, which is not supported; save as `{little}` \
                 (e.g. `a.astype('{little}')`)"
            )));
        }
        d => {
            return Err(bad(std::format!(
                "dtype `{d}` is not one of <f4, <f8, <i4, <i8"
            )));
        }
    };
    let fortran = field(dict, "fortran_order")?;
    if fortran.starts_with("True") {
        return Err(bad(
            "`fortran_order` is True; save a C-ordered array (np.ascontiguousarray)",
        ));
    }
    if !fortran.starts_with("False") {
        return Err(bad(std::format!(
            "`fortran_order` is neither True nor False: `{}`",
            clip(fortran)
        )));
    }
    let shape_text = field(dict, "shape")?;
    let shape_text = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| {
            bad(std::format!(
                "`shape` is not a tuple: `{}`",
                clip(shape_text)
            ))
        })?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>().map_err(|_| {
                bad(std::format!(
                    "`shape` ({shape_text}): `{}` is not a count",
                    clip(s)
                ))
            })
        })
        .collect::<Result<_, _>>()?;
    let need = shape
        .iter()
        .try_fold(dtype.size(), |n, &d| n.checked_mul(d))
        .ok_or_else(|| {
            bad(std::format!(
                "`shape` ({shape_text}) overflows the address space"
            ))
        })?;
    let data = &bytes[end..];
    if data.len() != need {
        return Err(bad(std::format!(
            "the body holds {} bytes where `shape` ({shape_text}) of {} needs {need}",
            data.len(),
            dtype.name()
        )));
    }
    Ok(NpyArray { shape, dtype, data })
}

/// An NPY v1.0 file holding one little-endian f64 (`<f8`) C-order matrix of shape
/// `(rows, cols)`, `values` row-major. The header dict is space-padded and `\n`-ended so
/// that the data starts on a 64-byte boundary, as numpy writes it; `numpy.load` and
/// [`parse_npy`] read it.
///
/// # Errors
/// [`PreprocessError::Shape`] when `values` does not hold `rows · cols` numbers.
pub fn write_npy_f64(rows: usize, cols: usize, values: &[f64]) -> Result<Vec<u8>, PreprocessError> {
    let expected = rows.checked_mul(cols);
    if expected != Some(values.len()) {
        return Err(PreprocessError::Shape {
            what: "an NPY matrix",
            expected,
            actual: values.len(),
        });
    }
    let dict =
        std::format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + header length (2) + dict + `\n`, padded to 64 bytes.
    let unpadded = 10 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    // Two numbers of at most 20 digits: the dict is under 100 bytes, the header 128.
    let len = u16::try_from(header_len).expect("an NPY dict of two integers fits in u16");
    let mut out = Vec::with_capacity(10 + header_len + 8 * values.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// The text after `'name':` in the header dict (either quote style).
fn field<'h>(dict: &'h str, name: &str) -> Result<&'h str, PreprocessError> {
    for q in ['\'', '"'] {
        let key = std::format!("{q}{name}{q}");
        if let Some(i) = dict.find(&key) {
            let rest = dict[i + key.len()..].trim_start();
            if let Some(rest) = rest.strip_prefix(':') {
                return Ok(rest.trim_start());
            }
        }
    }
    Err(bad(std::format!(
        "the header has no `{name}`: `{}`",
        clip(dict)
    )))
}

/// The contents of a quoted string at the start of `text`.
fn quoted(text: &str) -> Option<&str> {
    let q = text.chars().next().filter(|c| matches!(c, '\'' | '"'))?;
    let rest = &text[1..];
    rest.find(q).map(|end| &rest[..end])
}

/// At most 60 characters of header text, for messages.
fn clip(text: &str) -> String {
    let mut out: String = text.chars().take(60).collect();
    if text.chars().nth(60).is_some() {
        out.push('…');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(header: &str, body: &[u8]) -> Vec<u8> {
        let mut v = b"\x93NUMPY\x01\x00".to_vec();
        v.extend((header.len() as u16).to_le_bytes());
        v.extend(header.as_bytes());
        v.extend(body);
        v
    }

    fn problem(r: Result<NpyArray<'_>, PreprocessError>) -> String {
        match r {
            Err(PreprocessError::Cloud { problem, .. }) => problem,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_good_array_reads_back() {
        let body: Vec<u8> = [1i32, -2].iter().flat_map(|v| v.to_le_bytes()).collect();
        let bytes = npy(
            "{'descr': '<i4', 'fortran_order': False, 'shape': (1, 2), }\n",
            &body,
        );
        let a = parse_npy(&bytes).unwrap();
        assert_eq!((a.shape.clone(), a.dtype), (vec![1, 2], NpyDtype::I4));
        assert_eq!(a.values_f64(), vec![1.0, -2.0]);
    }

    #[test]
    fn truncation_says_where() {
        assert!(problem(parse_npy(b"\x93NUMPY\x01")).contains("truncated at byte 7"));
        assert!(problem(parse_npy(b"\x93NUM")).contains("truncated at byte 4"));
        assert!(problem(parse_npy(b"PK\x03\x04")).contains("no NUMPY magic"));
        let full = npy(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (0,), }",
            &[],
        );
        assert!(problem(parse_npy(&full[..20])).contains("truncated at byte 20"));
    }

    #[test]
    fn written_matrices_read_back_aligned_and_short_ones_are_refused() {
        let values = [1.5, -0.0, f64::NAN, 1e300, 7.0, f64::MIN_POSITIVE];
        for (rows, cols) in [(2, 3), (3, 2), (0, 7)] {
            let n = rows * cols;
            let bytes = write_npy_f64(rows, cols, &values[..n]).unwrap();
            let len = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
            assert_eq!((10 + len) % 64, 0, "data aligned to 64 bytes");
            assert_eq!(bytes[10 + len - 1], b'\n');
            let a = parse_npy(&bytes).unwrap();
            assert_eq!((a.shape.clone(), a.dtype), (vec![rows, cols], NpyDtype::F8));
            let back: Vec<u64> = a.values_f64().iter().map(|v| v.to_bits()).collect();
            let want: Vec<u64> = values[..n].iter().map(|v| v.to_bits()).collect();
            assert_eq!(back, want);
        }
        assert_eq!(
            write_npy_f64(2, 3, &values[..5]),
            Err(PreprocessError::Shape {
                what: "an NPY matrix",
                expected: Some(6),
                actual: 5
            })
        );
        assert!(write_npy_f64(usize::MAX, 2, &[]).is_err());
    }

    #[test]
    fn header_fields_are_named() {
        let p = problem(parse_npy(&npy("[1, 2, 3]", &[])));
        assert!(p.contains("not a Python dict"), "{p}");
        let p = problem(parse_npy(&npy(
            "{'descr': '>f4', 'fortran_order': False, 'shape': (1, 2), }",
            &[0; 8],
        )));
        assert!(p.contains("big-endian") && p.contains("<f4"), "{p}");
        let p = problem(parse_npy(&npy(
            "{'descr': '<u2', 'fortran_order': False, 'shape': (1,), }",
            &[0; 2],
        )));
        assert!(p.contains("<u2"), "{p}");
        let p = problem(parse_npy(&npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 8), }",
            &[],
        )));
        assert!(p.contains("overflows"), "{p}");
        let p = problem(parse_npy(&npy(
            "{'descr': '<f8', 'fortran_order': True, 'shape': (1,), }",
            &[0; 8],
        )));
        assert!(p.contains("fortran_order"), "{p}");
        let p = problem(parse_npy(&npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }",
            &[0; 8],
        )));
        assert!(p.contains("8 bytes") && p.contains("16"), "{p}");
    }
}
