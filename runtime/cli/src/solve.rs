//! `unicorrn solve`: a pose from a correspondence file, without the model.

use serde_json::json;
use unicorrn_geometry::{RansacOptions, essential_ransac, pnp_ransac, rigid_ransac};

use crate::CliError;
use crate::args::{SolveArgs, SolveKind};
use crate::report::{pose_json, relative_pose_json, write_out};
use crate::run::finite_transform;

/// Columns per row for each estimator.
fn columns(kind: SolveKind) -> usize {
    match kind {
        SolveKind::Rigid => 6,
        SolveKind::Pnp => 5,
        SolveKind::Essential => 4,
    }
}

/// Rows of `cols` comma-separated numbers; one optional header line (the first line that
/// is not blank or a comment), blank lines and `#` comments skipped.
///
/// # Errors
/// A message naming the line, the value and the problem (another separator, a non-number,
/// the wrong count), or saying that the file holds no rows.
pub fn read_rows(text: &str, cols: usize) -> Result<Vec<Vec<f64>>, String> {
    let mut rows = Vec::new();
    let mut first = true;
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let header_allowed = std::mem::replace(&mut first, false);
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        match parsed {
            Ok(row) if row.len() == cols => {
                if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                    return Err(format!("line {}: {v} is not a finite number", n + 1));
                }
                rows.push(row);
            }
            Ok(row) => {
                return Err(format!(
                    "line {}: {} values, expected {cols}",
                    n + 1,
                    row.len()
                ));
            }
            Err(_) if header_allowed && !looks_numeric(line) => {} // the header
            Err(_) => {
                let hint = [';', '\t', ' ']
                    .into_iter()
                    .find(|c| fields.len() == 1 && line.contains(*c))
                    .map_or(String::new(), |c| {
                        format!(" (separated by {c:?}? the separator is a comma)")
                    });
                return Err(format!(
                    "line {}: not {cols} numbers: `{line}`{hint}",
                    n + 1
                ));
            }
        }
    }
    if rows.is_empty() {
        return Err(format!("no rows of {cols} comma-separated numbers"));
    }
    Ok(rows)
}

/// Whether a line starts like a number (so it is data, not a header of names).
fn looks_numeric(line: &str) -> bool {
    line.starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '.'))
}

/// Runs `solve` and prints the pose as JSON.
///
/// # Errors
/// [`CliError`]: usage (missing intrinsics), unreadable file, malformed rows, or a solver
/// error (too few / degenerate correspondences).
pub fn run(a: &SolveArgs) -> Result<(), CliError> {
    let intrinsics = match (a.kind, a.intrinsics) {
        (SolveKind::Rigid, _) => None,
        (_, Some(k)) => Some(k),
        (kind, None) => {
            return Err(CliError::usage(format!(
                "solve {}: --intrinsics fx,fy,cx,cy is required",
                if kind == SolveKind::Pnp {
                    "pnp"
                } else {
                    "essential"
                }
            )));
        }
    };
    let text = unicorrn_model::read_text_bounded(
        &a.file,
        "correspondence table",
        unicorrn_model::MAX_TABLE_FILE_BYTES,
    )
    .map_err(|e| CliError::new(e.to_string()))?;
    let rows = read_rows(&text, columns(a.kind))
        .map_err(|e| CliError::new(format!("{}: {e}", a.file.display())))?;
    let threshold = a.threshold.unwrap_or(match a.kind {
        SolveKind::Rigid => 0.05,
        SolveKind::Pnp => 8.0,
        SolveKind::Essential => 1.0,
    });
    let options = RansacOptions::new(threshold).with_seed(a.seed);
    let solver_error =
        |e: unicorrn_geometry::GeometryError| CliError::new(format!("{}: {e}", a.file.display()));
    // serde_json writes NaN as null: a pose that is not finite is an error, not a result.
    let finite = |t: &unicorrn_geometry::RigidTransform| {
        if finite_transform(t) {
            Ok(())
        } else {
            Err(CliError::new(format!(
                "{}: the estimated pose is NaN or infinite",
                a.file.display()
            )))
        }
    };
    let doc = match (a.kind, intrinsics) {
        (SolveKind::Rigid, _) => {
            let p1: Vec<[f64; 3]> = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
            let p2: Vec<[f64; 3]> = rows.iter().map(|r| [r[3], r[4], r[5]]).collect();
            let e = rigid_ransac(&p1, &p2, &options).map_err(solver_error)?;
            finite(&e.model)?;
            pose_json("maps point 1 onto point 2: p2 = R p1 + t", &e)
        }
        (SolveKind::Pnp, Some(k)) => {
            let px: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
            let world: Vec<[f64; 3]> = rows.iter().map(|r| [r[2], r[3], r[4]]).collect();
            let e = pnp_ransac(&px, &world, &k, &options).map_err(solver_error)?;
            finite(&e.model)?;
            pose_json("camera from world: x_cam = R X + t", &e)
        }
        (SolveKind::Essential, Some(k)) => {
            let p1: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
            let p2: Vec<[f64; 2]> = rows.iter().map(|r| [r[2], r[3]]).collect();
            let e = essential_ransac(&p1, &p2, &k, &k, &options).map_err(solver_error)?;
            finite(&e.model.pose)?;
            relative_pose_json(&e)
        }
        (_, None) => return Err(CliError::usage("--intrinsics is required")),
    };
    let mut doc = doc;
    doc["correspondences"] = rows.len().into();
    doc["threshold"] = json!(threshold);
    let mut text = serde_json::to_string_pretty(&doc)
        .map_err(|e| CliError::new(format!("cannot encode: {e}")))?;
    text.push('\n');
    write_out(None, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_skip_the_header_and_name_bad_lines() {
        assert_eq!(
            read_rows("u,v,X,Y,Z\n1,2,3,4,5\n# c\n\n", 5).unwrap(),
            vec![vec![1.0, 2.0, 3.0, 4.0, 5.0]]
        );
        assert!(read_rows("1,2,3\n", 4).unwrap_err().contains("line 1"));
        assert!(
            read_rows("1,2,3,4\n1,x,3,4\n", 4)
                .unwrap_err()
                .contains("line 2")
        );
    }

    #[test]
    fn other_separators_and_empty_files_are_named() {
        // Used to read as a header and then nothing: "need at least 3 correspondences, got 0".
        let e = read_rows("1;2;3;4\n5;6;7;8\n", 4).unwrap_err();
        assert!(e.contains("line 1") && e.contains("';'"), "{e}");
        let e = read_rows("u1;v1;u2;v2\n1;2;3;4\n", 4).unwrap_err();
        assert!(e.contains("line 2") && e.contains("';'"), "{e}");
        let e = read_rows("1\t2\t3\t4\n", 4).unwrap_err();
        assert!(e.contains("'\\t'"), "{e}");
        assert!(
            read_rows("# only a comment\n", 4)
                .unwrap_err()
                .contains("no rows")
        );
        assert!(read_rows("a,b,c,d\n", 4).unwrap_err().contains("no rows"));
        let e = read_rows("1,2,3,nan\n", 4).unwrap_err();
        assert!(e.contains("line 1") && e.contains("NaN"), "{e}");
        // A second header-like line is an error, not a skipped header.
        assert!(
            read_rows("a,b,c,d\nx,y,z,w\n1,2,3,4\n", 4)
                .unwrap_err()
                .contains("line 2")
        );
    }
}
