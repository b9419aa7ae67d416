//! Camera pose from 2-D ↔ 3-D correspondences: P3P inside RANSAC with a pixel threshold,
//! then Gauss-Newton on the reprojection error of all inliers. The same model as OpenCV's
//! `solvePnPRansac(SOLVEPNP_P3P)` of the official 2D-3D benchmarks, but our own search
//! (LO-RANSAC, MSAC, cheirality); [`crate::pnp_ransac_opencv`] reproduces OpenCV's.

use alloc::vec::Vec;
use glam::{DVec2, DVec3};

use crate::degeneracy::{check_spread2, check_spread3, collinear3};
use crate::error::{GeometryError, Result};
use crate::intrinsics::Intrinsics;
use crate::linalg::{so3_exp, solve_spd};
use crate::math::is_positive;
use crate::p3p;
use crate::point::{Point2, Point3, check_pairs, finite2, finite3};
use crate::ransac::{self, Problem, RansacEstimate, RansacOptions, pick};
use crate::transform::RigidTransform;

/// Fewest correspondences [`pnp_ransac`] accepts: a P3P sample has up to four solutions and
/// needs at least one more point to choose among them (OpenCV's limit too).
pub const PNP_MIN_CORRESPONDENCES: usize = 4;

/// Gauss-Newton iterations of the final polish.
const REFINE_ITERATIONS: usize = 20;

/// The camera pose (world → camera, `x_cam = R·X + t`) that projects the most `world[i]`
/// within `options.threshold` pixels of `pixels[i]`, refined on all of them.
///
/// [`crate::metrics::TWO_D_THREE_D`] runs it at the official 8 px for all 50 000 iterations
/// (confidence 1). The official scripts' OpenCV call leaves the confidence at its default
/// 0.99 and so stops adaptively: [`crate::pnp_ransac_opencv`] with
/// [`crate::OpencvPnpOptions::OFFICIAL`] reproduces it.
///
/// # Errors
/// Length mismatch, fewer than [`PNP_MIN_CORRESPONDENCES`], NaN, invalid intrinsics or
/// options; `CoincidentPoints` / `CollinearPoints` for degenerate world points or pixels;
/// [`GeometryError::NoConsensus`].
pub fn pnp_ransac<Px: Point2, W: Point3>(
    pixels: &[Px],
    world: &[W],
    intrinsics: &Intrinsics,
    options: &RansacOptions,
) -> Result<RansacEstimate<RigidTransform>> {
    options.validate()?;
    intrinsics.validate()?;
    check_pairs(
        "pixels",
        pixels.len(),
        "world",
        world.len(),
        PNP_MIN_CORRESPONDENCES,
    )?;
    let px = finite2(pixels, "pixels")?;
    let w = finite3(world, "world")?;
    check_spread3(&w, "world")?;
    check_spread2(&px, "pixels")?;
    let key = |i: usize| [px[i].x, px[i].y, w[i].x, w[i].y, w[i].z];
    let build = |order: &[usize]| {
        let pixels = pick(&px, order);
        PnpProblem {
            bearings: pixels.iter().map(|p| intrinsics.bearing(*p)).collect(),
            pixels,
            world: pick(&w, order),
            k: *intrinsics,
        }
    };
    ransac::run_canonical(px.len(), key, build, options)
}

/// Minimises the squared reprojection error `Σ ‖π(K·(R·Xᵢ + t)) − uᵢ‖²` by Gauss-Newton
/// from `initial` (steps `R ← exp([δω]×)·R`, `t ← exp([δω]×)·t + δt`, halved until the cost
/// drops). Points behind the camera are ignored.
///
/// # Errors
/// Length mismatch, fewer than 3 correspondences, NaN, invalid intrinsics;
/// `NonFinite` if `initial` is not finite.
pub fn refine_pnp<Px: Point2, W: Point3>(
    pixels: &[Px],
    world: &[W],
    intrinsics: &Intrinsics,
    initial: &RigidTransform,
) -> Result<RigidTransform> {
    intrinsics.validate()?;
    check_pairs("pixels", pixels.len(), "world", world.len(), 3)?;
    let px = finite2(pixels, "pixels")?;
    let w = finite3(world, "world")?;
    if !(initial.rotation.is_finite() && initial.translation.is_finite()) {
        return Err(GeometryError::NonFinite {
            input: "initial",
            index: 0,
        });
    }
    let all: Vec<usize> = (0..px.len()).collect();
    Ok(gauss_newton(
        &px,
        &w,
        &all,
        intrinsics,
        initial,
        REFINE_ITERATIONS,
    ))
}

fn reprojection_sq(k: &Intrinsics, pose: &RigidTransform, x: DVec3, u: DVec2) -> f64 {
    k.project(pose.apply(x))
        .map_or(f64::INFINITY, |p| (p - u).length_squared())
}

fn cost(px: &[DVec2], w: &[DVec3], idx: &[usize], k: &Intrinsics, pose: &RigidTransform) -> f64 {
    idx.iter()
        .map(|&i| reprojection_sq(k, pose, w[i], px[i]))
        .filter(|c| c.is_finite())
        .sum()
}

pub(crate) fn gauss_newton(
    px: &[DVec2],
    w: &[DVec3],
    idx: &[usize],
    k: &Intrinsics,
    initial: &RigidTransform,
    iterations: usize,
) -> RigidTransform {
    let mut pose = *initial;
    let mut current = cost(px, w, idx, k, &pose);
    for _ in 0..iterations {
        // Normal equations JᵀJ·δ = −Jᵀr for δ = (δω, δt), with ∂p_cam/∂δ = [−[p]×, I].
        let mut jtj = [0.0; 36];
        let mut jtr = [0.0; 6];
        for &i in idx {
            let p = pose.apply(w[i]);
            if !is_positive(p.z) {
                continue;
            }
            let (iz, iz2) = (1.0 / p.z, 1.0 / (p.z * p.z));
            let proj = DVec2::new(k.fx * p.x * iz + k.cx, k.fy * p.y * iz + k.cy);
            let r = proj - px[i];
            // Rows of ∂π/∂p.
            let du = DVec3::new(k.fx * iz, 0.0, -k.fx * p.x * iz2);
            let dv = DVec3::new(0.0, k.fy * iz, -k.fy * p.y * iz2);
            for (row, res) in [(du, r.x), (dv, r.y)] {
                // ∂/∂δω of row·(δω × p) = (p × row)·δω.
                let jw = p.cross(row);
                let j = [jw.x, jw.y, jw.z, row.x, row.y, row.z];
                for a in 0..6 {
                    jtr[a] += j[a] * res;
                    for b in 0..6 {
                        jtj[a * 6 + b] += j[a] * j[b];
                    }
                }
            }
        }
        // A whisper of damping keeps the system positive definite on near-degenerate sets.
        let trace: f64 = (0..6).map(|a| jtj[a * 7]).sum();
        for a in 0..6 {
            jtj[a * 7] += 1e-12 * trace + 1e-300;
        }
        let Some(step) = solve_spd(&jtj, &jtr.map(|x| -x)) else {
            break;
        };
        let mut scale = 1.0;
        let mut accepted = false;
        for _ in 0..8 {
            let dw = DVec3::new(step[0], step[1], step[2]) * scale;
            let dt = DVec3::new(step[3], step[4], step[5]) * scale;
            let r = so3_exp(dw);
            let candidate = RigidTransform::new(r * pose.rotation, r * pose.translation + dt);
            let c = cost(px, w, idx, k, &candidate);
            if c < current {
                (pose, current, accepted) = (candidate, c, true);
                break;
            }
            scale *= 0.5;
        }
        let tiny = step.iter().map(|s| s * s).sum::<f64>() < 1e-24;
        if !accepted || tiny {
            break;
        }
    }
    pose
}

struct PnpProblem {
    pixels: Vec<DVec2>,
    bearings: Vec<DVec3>,
    world: Vec<DVec3>,
    k: Intrinsics,
}

impl Problem for PnpProblem {
    type Model = RigidTransform;
    const SAMPLE_SIZE: usize = 3;

    fn len(&self) -> usize {
        self.pixels.len()
    }

    fn fit_sample(&self, sample: &[usize], out: &mut Vec<RigidTransform>) {
        let &[a, b, c] = sample else { return };
        let x = [self.world[a], self.world[b], self.world[c]];
        if collinear3(x[0], x[1], x[2]) {
            return;
        }
        let y = [self.bearings[a], self.bearings[b], self.bearings[c]];
        p3p::solve(&y, &x, out);
    }

    fn refine(&self, inliers: &[usize], current: &RigidTransform, out: &mut Vec<RigidTransform>) {
        out.push(gauss_newton(
            &self.pixels,
            &self.world,
            inliers,
            &self.k,
            current,
            REFINE_ITERATIONS,
        ));
    }

    fn residual_sq(&self, model: &RigidTransform, i: usize) -> f64 {
        reprojection_sq(&self.k, model, self.world[i], self.pixels[i])
    }
}
