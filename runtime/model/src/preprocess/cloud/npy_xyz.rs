//! The two formats without a header of their own: NPY arrays of shape `(N, 3)` and `x y z`
//! text.

use std::vec::Vec;

use super::{PreprocessError, bad};
use crate::preprocess::parse_npy;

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
/// [`parse_npy`](crate::parse_npy), the workspace's one NPY reader).
///
/// # Errors
/// [`PreprocessError::Cloud`] for a bad magic or header, another dtype, Fortran order,
/// another shape, or a truncated body, naming the field.
pub fn read_npy(bytes: &[u8]) -> Result<Vec<[f64; 3]>, PreprocessError> {
    let array = parse_npy(bytes)?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
