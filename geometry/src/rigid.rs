//! Robust rigid registration of 3-D ↔ 3-D correspondences: RANSAC over 3-point Kabsch fits,
//! inliers by the Euclidean distance of each correspondence, then a least-squares polish on
//! all inliers. The same model as Open3D's `registration_ransac_based_on_correspondence` with
//! point-to-point estimation, but not its search: [`crate::rigid_ransac_open3d`] reproduces
//! that one (the official benchmarks') and lists the differences.

use alloc::vec::Vec;
use glam::DVec3;

use crate::degeneracy::{check_spread3, collinear3};
use crate::error::Result;
use crate::kabsch::procrustes;
use crate::point::{Point3, check_pairs, finite3};
use crate::ransac::{self, Problem, RansacEstimate, RansacOptions, pick};
use crate::transform::RigidTransform;

/// Finds the rigid transform mapping `source[i]` onto `target[i]` for as many `i` as possible:
/// inliers are pairs with `‖R·source[i] + t − target[i]‖ ≤ options.threshold` (metres).
///
/// The official 3DMatch settings are `RansacOptions { threshold: 0.05, confidence: 1.0,
/// max_iterations: 50_000, .. }` with `source` = predicted target-cloud points and
/// `target` = the source-cloud queries (it estimates `tgt2src`); to reproduce the official
/// estimator itself use [`crate::rigid_ransac_open3d`].
///
/// # Errors
/// Length, count (< 3) and NaN errors as [`crate::kabsch`]; `CoincidentPoints` /
/// `CollinearPoints` when a whole cloud is degenerate; [`crate::GeometryError::NoConsensus`]
/// when no sample yields a model; `InvalidParameter` for bad options.
pub fn rigid_ransac<P: Point3>(
    source: &[P],
    target: &[P],
    options: &RansacOptions,
) -> Result<RansacEstimate<RigidTransform>> {
    options.validate()?;
    check_pairs("source", source.len(), "target", target.len(), 3)?;
    let src = finite3(source, "source")?;
    let tgt = finite3(target, "target")?;
    check_spread3(&src, "source")?;
    check_spread3(&tgt, "target")?;
    let key = |i: usize| {
        let (p, q) = (src[i], tgt[i]);
        [p.x, p.y, p.z, q.x, q.y, q.z]
    };
    let build = |order: &[usize]| RigidProblem {
        source: pick(&src, order),
        target: pick(&tgt, order),
    };
    ransac::run_canonical(src.len(), key, build, options)
}

struct RigidProblem {
    source: Vec<DVec3>,
    target: Vec<DVec3>,
}

impl Problem for RigidProblem {
    type Model = RigidTransform;
    const SAMPLE_SIZE: usize = 3;

    fn len(&self) -> usize {
        self.source.len()
    }

    fn fit_sample(&self, sample: &[usize], out: &mut Vec<RigidTransform>) {
        if let [a, b, c] = *sample {
            let degenerate = |p: &[DVec3]| collinear3(p[a], p[b], p[c]);
            if degenerate(&self.source) || degenerate(&self.target) {
                return;
            }
        }
        let pairs = sample
            .iter()
            .map(|&i| (self.source[i], self.target[i], 1.0));
        if let Some(fit) = procrustes(pairs, false) {
            out.push(fit.rigid());
        }
    }

    fn residual_sq(&self, model: &RigidTransform, i: usize) -> f64 {
        (model.apply(self.source[i]) - self.target[i]).length_squared()
    }
}
