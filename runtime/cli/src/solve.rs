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
    let rows = unicorrn_model::parse_csv_rows(&text, columns(a.kind))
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
