//! Poses from a [`MatchSet`]: the rigid transform between two scans, a camera's pose in a
//! cloud, the relative pose of two cameras (geometry crate solvers, seeded RANSAC).

use unicorrn_geometry::{
    Intrinsics, RansacEstimate, RansacOptions, RelativePose, RigidTransform, essential_ransac,
    pnp_ransac, rigid_ransac,
};

use crate::{Coords, InputName, MatchSet, PipelineError};

fn pixels(c: &Coords, what: InputName) -> Result<&[[f64; 2]], PipelineError> {
    match c {
        Coords::Pixels(p) => Ok(p),
        Coords::Points(_) => Err(PipelineError::input(what, "expected pixels, found points")),
    }
}

fn points(c: &Coords, what: InputName) -> Result<&[[f64; 3]], PipelineError> {
    match c {
        Coords::Points(p) => Ok(p),
        Coords::Pixels(_) => Err(PipelineError::input(what, "expected points, found pixels")),
    }
}

/// The rigid transform mapping the query points onto their matches (`match ≈ R·query + t`),
/// RANSAC with `options.threshold` in the clouds' units.
///
/// # Errors
/// [`PipelineError::Input`] when the sides are not both points;
/// [`PipelineError::Geometry`] when too few or degenerate matches remain.
pub fn rigid_pose(
    set: &MatchSet,
    options: &RansacOptions,
) -> Result<RansacEstimate<RigidTransform>, PipelineError> {
    let src = points(&set.queries, InputName::Queries)?;
    let tgt = points(&set.matches, InputName::Matches)?;
    rigid_ransac(src, tgt, options).map_err(PipelineError::geometry("rigid RANSAC"))
}

/// The camera-from-world pose of the image side (P3P RANSAC with `options.threshold` in
/// pixels, Gauss-Newton on the inliers), whichever side of `set` the image is on.
///
/// # Errors
/// [`PipelineError::Input`] unless one side is pixels and the other points;
/// [`PipelineError::Geometry`] for too few or degenerate matches, or bad intrinsics.
pub fn camera_pose(
    set: &MatchSet,
    intrinsics: &Intrinsics,
    options: &RansacOptions,
) -> Result<RansacEstimate<RigidTransform>, PipelineError> {
    let (px, world) = match (&set.queries, &set.matches) {
        (Coords::Pixels(p), Coords::Points(w)) | (Coords::Points(w), Coords::Pixels(p)) => {
            (p.as_slice(), w.as_slice())
        }
        _ => {
            return Err(PipelineError::input(
                InputName::Matches,
                "a camera pose needs pixels on one side and points on the other",
            ));
        }
    };
    pnp_ransac(px, world, intrinsics, options).map_err(PipelineError::geometry("PnP RANSAC"))
}

/// The pose of camera 2 (matches) relative to camera 1 (queries), `x₂ = R·x₁ + t` with a
/// unit translation, from the essential matrix (5-point RANSAC, threshold in pixels; both
/// images taken with `intrinsics`).
///
/// # Errors
/// [`PipelineError::Input`] when the sides are not both pixels;
/// [`PipelineError::Geometry`] for too few or degenerate matches.
pub fn relative_pose(
    set: &MatchSet,
    intrinsics: &Intrinsics,
    options: &RansacOptions,
) -> Result<RansacEstimate<RelativePose>, PipelineError> {
    let p1 = pixels(&set.queries, InputName::Queries)?;
    let p2 = pixels(&set.matches, InputName::Matches)?;
    essential_ransac(p1, p2, intrinsics, intrinsics, options)
        .map_err(PipelineError::geometry("essential RANSAC"))
}
