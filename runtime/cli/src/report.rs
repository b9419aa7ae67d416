//! The result document every model command prints (and `unicorrn request` prints the same),
//! and writing it in the chosen format.

use std::io::Write as _;
use std::path::Path;

use serde_json::{Value, json};
use unicorrn_geometry::{RansacEstimate, RelativePose, RigidTransform};
use unicorrn_pipeline::MatchSet;

use crate::args::{OutputArgs, OutputFormat};
use crate::{CliError, output};

/// What the confidence numbers are, said once in every JSON result.
pub const CONFIDENCE_NOTE: &str =
    "raw `info` logit of the model (unbounded; the official examples keep >= 3.8)";

/// A rigid transform as JSON: `rotation` (3×3 row-major), `translation`, `matrix` (4×4).
pub fn transform_json(t: &RigidTransform) -> Value {
    json!({
        "rotation": t.rotation_rows(),
        "translation": t.translation.to_array(),
        "matrix": t.to_matrix4(),
    })
}

/// A RANSAC pose as JSON: the transform, `inliers` (indices into the match list) and
/// `num_inliers`, with what the transform means.
pub fn pose_json(meaning: &str, estimate: &RansacEstimate<RigidTransform>) -> Value {
    let mut v = transform_json(&estimate.model);
    v["meaning"] = meaning.into();
    v["inliers"] = json!(estimate.inliers);
    v["num_inliers"] = estimate.inliers.len().into();
    v["iterations"] = estimate.iterations.into();
    v
}

/// A relative pose as JSON (unit translation), with the essential matrix.
pub fn relative_pose_json(estimate: &RansacEstimate<RelativePose>) -> Value {
    let e = estimate.model.essential.transpose().to_cols_array_2d();
    let mut v = pose_json(
        "camera 2 from camera 1: x2 = R x1 + t, |t| = 1 (scale is unobservable)",
        &RansacEstimate {
            model: estimate.model.pose,
            inliers: estimate.inliers.clone(),
            iterations: estimate.iterations,
        },
    );
    v["essential"] = json!(e);
    v["in_front"] = estimate.model.in_front.into();
    v
}

/// The JSON result of a model command: header fields, then `matches`.
///
/// # Errors
/// [`CliError`] when the set's columns disagree (a bug, reported rather than hidden).
pub fn result_json(header: Value, set: &MatchSet) -> Result<Value, CliError> {
    let mut doc = header;
    doc["confidence_scale"] = CONFIDENCE_NOTE.into();
    doc["num_matches"] = set.len().into();
    doc["query_space"] = set.queries.space().into();
    doc["match_space"] = set.matches.space().into();
    doc["matches"] = output::matches_json(set).map_err(|e| CliError::new(e.to_string()))?;
    Ok(doc)
}

/// Writes `bytes` to `path`, or to standard output.
///
/// # Errors
/// [`CliError`] naming the file.
pub fn write_out(path: Option<&Path>, bytes: &[u8]) -> Result<(), CliError> {
    match path {
        Some(p) => std::fs::write(p, bytes)
            .map_err(|e| CliError::new(format!("cannot write {}: {e}", p.display()))),
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(bytes)
                .and_then(|()| out.flush())
                .map_err(|e| CliError::new(format!("cannot write the result: {e}")))
        }
    }
}

/// Writes the result in the format `out` asks for: the JSON document, or the match table
/// as CSV / NPY.
///
/// # Errors
/// [`CliError`] when writing fails, or NPY is asked for on a terminal.
pub fn emit(out: &OutputArgs, doc: &Value, set: &MatchSet) -> Result<(), CliError> {
    let bytes = match out.format {
        OutputFormat::Json => {
            let mut s = serde_json::to_string_pretty(doc)
                .map_err(|e| CliError::new(format!("cannot encode the result: {e}")))?;
            s.push('\n');
            s.into_bytes()
        }
        OutputFormat::Csv => output::to_csv(set)
            .map_err(|e| CliError::new(e.to_string()))?
            .into_bytes(),
        OutputFormat::Npy => {
            if out.output.is_none() && std::io::IsTerminal::is_terminal(&std::io::stdout()) {
                return Err(CliError::usage(
                    "--format npy writes binary: give --output FILE or redirect standard output",
                ));
            }
            output::to_npy(set).map_err(|e| CliError::new(e.to_string()))?
        }
    };
    write_out(out.output.as_deref(), &bytes)
}
