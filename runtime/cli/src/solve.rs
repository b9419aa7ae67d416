//! `unicorrn solve`: a pose from a correspondence file, without the model.

use serde_json::json;
use unicorrn_geometry::{RansacOptions, essential_ransac, pnp_ransac, rigid_ransac};

use crate::CliError;
use crate::args::{SolveArgs, SolveKind};
use crate::report::{pose_json, relative_pose_json, write_out};
use crate::run::parse_intrinsics;

/// Columns per row for each estimator.
fn columns(kind: SolveKind) -> usize {
    match kind {
        SolveKind::Rigid => 6,
        SolveKind::Pnp => 5,
        SolveKind::Essential => 4,
    }
}

/// Rows of `cols` numbers; an optional header line, blank lines and `#` comments skipped.
///
/// # Errors
/// A message naming the line.
pub fn read_rows(text: &str, cols: usize) -> Result<Vec<Vec<f64>>, String> {
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        match parsed {
            Ok(row) if row.len() == cols => rows.push(row),
            Ok(row) => {
                return Err(format!(
                    "line {}: {} values, expected {cols}",
                    n + 1,
                    row.len()
                ));
            }
            Err(_) if rows.is_empty() => {} // the header
            Err(_) => return Err(format!("line {}: not numbers: `{line}`", n + 1)),
        }
    }
    Ok(rows)
}

/// Runs `solve` and prints the pose as JSON.
///
/// # Errors
/// [`CliError`]: usage (missing intrinsics), unreadable file, malformed rows, or a solver
/// error (too few / degenerate correspondences).
pub fn run(a: &SolveArgs) -> Result<(), CliError> {
    let intrinsics = match (a.kind, &a.intrinsics) {
        (SolveKind::Rigid, _) => None,
        (_, Some(text)) => Some(parse_intrinsics(text)?),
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
    let text = std::fs::read_to_string(&a.file)
        .map_err(|e| CliError::new(format!("cannot read {}: {e}", a.file.display())))?;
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
    let doc = match (a.kind, intrinsics) {
        (SolveKind::Rigid, _) => {
            let p1: Vec<[f64; 3]> = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
            let p2: Vec<[f64; 3]> = rows.iter().map(|r| [r[3], r[4], r[5]]).collect();
            let e = rigid_ransac(&p1, &p2, &options).map_err(solver_error)?;
            pose_json("maps point 1 onto point 2: p2 = R p1 + t", &e)
        }
        (SolveKind::Pnp, Some(k)) => {
            let px: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
            let world: Vec<[f64; 3]> = rows.iter().map(|r| [r[2], r[3], r[4]]).collect();
            let e = pnp_ransac(&px, &world, &k, &options).map_err(solver_error)?;
            pose_json("camera from world: x_cam = R X + t", &e)
        }
        (SolveKind::Essential, Some(k)) => {
            let p1: Vec<[f64; 2]> = rows.iter().map(|r| [r[0], r[1]]).collect();
            let p2: Vec<[f64; 2]> = rows.iter().map(|r| [r[2], r[3]]).collect();
            let e = essential_ransac(&p1, &p2, &k, &k, &options).map_err(solver_error)?;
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
}
