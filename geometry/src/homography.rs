//! Plane-induced homographies `p₂ ~ H·p₁`: the normalised DLT and a 4-point RANSAC scored by
//! the transfer error in the second image (OpenCV's `findHomography` criterion).

use alloc::vec::Vec;
use glam::{DMat3, DVec2};

use crate::degeneracy::collinear2;
use crate::error::{GeometryError, Result};
use crate::essential::mat_from_row_major;
use crate::fundamental::hartley;
use crate::linalg::{frobenius, smallest_right_singular_vectors, solve_spd};
use crate::point::{Point2, planar_pairs};
use crate::ransac::{self, Problem, RansacEstimate, RansacOptions, pick, planar_key};

/// The homography with `points2[i] ~ H·points1[i]` from four or more correspondences
/// (normalised direct linear transform), scaled so that `H[2][2] = 1` when it is not ~0
/// (else to unit Frobenius norm).
///
/// # Errors
/// Length mismatch, fewer than 4, NaN; `CoincidentPoints` / `CollinearPoints`;
/// [`GeometryError::Decomposition`] if the SVD fails.
pub fn homography_dlt<P: Point2>(points1: &[P], points2: &[P]) -> Result<DMat3> {
    let (p1, p2) = planar_pairs(("points1", points1), ("points2", points2), 4)?;
    let idx: Vec<usize> = (0..p1.len()).collect();
    dlt(&p1, &p2, &idx).ok_or(GeometryError::Decomposition {
        what: "homography SVD",
    })
}

fn dlt(p1: &[DVec2], p2: &[DVec2], idx: &[usize]) -> Option<DMat3> {
    let (t1, n1) = hartley(idx.iter().map(|&i| p1[i]))?;
    let (t2, n2) = hartley(idx.iter().map(|&i| p2[i]))?;
    let mut rows = Vec::with_capacity(18 * n1.len());
    for (a, b) in n1.iter().zip(&n2) {
        // Two rows of (p₂ₕ × H·p₁ₕ) = 0 for row-major vec(H).
        rows.extend_from_slice(&[-a.x, -a.y, -1.0, 0.0, 0.0, 0.0, b.x * a.x, b.x * a.y, b.x]);
        rows.extend_from_slice(&[0.0, 0.0, 0.0, -a.x, -a.y, -1.0, b.y * a.x, b.y * a.y, b.y]);
    }
    let h = smallest_right_singular_vectors(&rows, 9, 1)?;
    let h = t2.inverse() * mat_from_row_major(&h[0]) * t1;
    let norm = frobenius(&h);
    let h22 = h.z_axis.z;
    let h = if h22.abs() > 1e-12 * norm {
        h * (1.0 / h22)
    } else {
        h * (1.0 / norm)
    };
    h.is_finite().then_some(h)
}

/// `H·p` in inhomogeneous coordinates; `None` for a point mapped to infinity.
pub fn apply_homography(h: &DMat3, p: DVec2) -> Option<DVec2> {
    let q = *h * p.extend(1.0);
    (q.z.abs() > 1e-300)
        .then(|| q.truncate() / q.z)
        .filter(|v| v.is_finite())
}

/// RANSAC over 4-point samples; inliers have `‖H·points1[i] − points2[i]‖ ≤
/// options.threshold` (pixels); refit by DLT on all inliers.
///
/// # Errors
/// As [`homography_dlt`], plus invalid options and [`GeometryError::NoConsensus`].
pub fn homography_ransac<P: Point2>(
    points1: &[P],
    points2: &[P],
    options: &RansacOptions,
) -> Result<RansacEstimate<DMat3>> {
    options.validate()?;
    let (p1, p2) = planar_pairs(("points1", points1), ("points2", points2), 4)?;
    let build = |order: &[usize]| HomographyProblem {
        p1: pick(&p1, order),
        p2: pick(&p2, order),
    };
    ransac::run_canonical(p1.len(), |i| planar_key(&p1, &p2, i), build, options)
}

/// Gauss-Newton on `Σ ‖π(H·p₁) − p₂‖²` over `idx`, with `H[2][2]` fixed to 1 (8 unknowns);
/// `None` when `H[2][2]` is ~0 or the system is singular.
fn refine_transfer(p1: &[DVec2], p2: &[DVec2], idx: &[usize], initial: &DMat3) -> Option<DMat3> {
    let h22 = initial.z_axis.z;
    let norm = frobenius(initial);
    if h22.is_nan() || h22.abs() <= 1e-8 * norm {
        return None;
    }
    let rows = crate::linalg::rows(&(*initial * (1.0 / h22)));
    let mut h = [
        rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
        rows[2][1],
    ];
    let to_mat =
        |h: &[f64; 8]| mat_from_row_major(&[h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0]);
    let cost = |h: &[f64; 8]| {
        let m = to_mat(h);
        idx.iter()
            .map(|&i| {
                apply_homography(&m, p1[i]).map_or(f64::INFINITY, |q| (q - p2[i]).length_squared())
            })
            .sum::<f64>()
    };
    let mut current = cost(&h);
    for _ in 0..10 {
        let mut jtj = [0.0; 64];
        let mut jtr = [0.0; 8];
        for &i in idx {
            let (x, y) = (p1[i].x, p1[i].y);
            let w = h[6] * x + h[7] * y + 1.0;
            if w.abs() < 1e-12 {
                continue;
            }
            let u = (h[0] * x + h[1] * y + h[2]) / w;
            let v = (h[3] * x + h[4] * y + h[5]) / w;
            let ju = [x / w, y / w, 1.0 / w, 0.0, 0.0, 0.0, -u * x / w, -u * y / w];
            let jv = [0.0, 0.0, 0.0, x / w, y / w, 1.0 / w, -v * x / w, -v * y / w];
            for (j, r) in [(ju, u - p2[i].x), (jv, v - p2[i].y)] {
                for a in 0..8 {
                    jtr[a] -= j[a] * r;
                    for b in 0..8 {
                        jtj[a * 8 + b] += j[a] * j[b];
                    }
                }
            }
        }
        let trace: f64 = (0..8).map(|a| jtj[a * 9]).sum();
        for a in 0..8 {
            jtj[a * 9] += 1e-12 * trace + 1e-300;
        }
        let step = solve_spd(&jtj, &jtr)?;
        let mut scale = 1.0;
        let mut accepted = false;
        for _ in 0..8 {
            let candidate: [f64; 8] = core::array::from_fn(|k| h[k] + scale * step[k]);
            let c = cost(&candidate);
            if c < current {
                (h, current, accepted) = (candidate, c, true);
                break;
            }
            scale *= 0.5;
        }
        if !accepted
            || step.iter().map(|s| s * s).sum::<f64>()
                < 1e-24 * (1.0 + h.iter().map(|v| v * v).sum::<f64>())
        {
            break;
        }
    }
    Some(to_mat(&h))
}

struct HomographyProblem {
    p1: Vec<DVec2>,
    p2: Vec<DVec2>,
}

impl Problem for HomographyProblem {
    type Model = DMat3;
    const SAMPLE_SIZE: usize = 4;

    fn len(&self) -> usize {
        self.p1.len()
    }

    fn fit_sample(&self, sample: &[usize], out: &mut Vec<DMat3>) {
        if let &[a, b, c, d] = sample {
            // Any three collinear points in either image make the 4-point system singular.
            for p in [&self.p1, &self.p2] {
                let triples = [(a, b, c), (a, b, d), (a, c, d), (b, c, d)];
                if triples
                    .iter()
                    .any(|&(i, j, k)| collinear2(p[i], p[j], p[k]))
                {
                    return;
                }
            }
        }
        out.extend(dlt(&self.p1, &self.p2, sample));
    }

    fn refine(&self, inliers: &[usize], current: &DMat3, out: &mut Vec<DMat3>) {
        // DLT minimises an algebraic error; polish it (and the current model) on the
        // transfer error itself.
        let start = dlt(&self.p1, &self.p2, inliers);
        for h in start.iter().chain(core::iter::once(current)) {
            out.push(*h);
            out.extend(refine_transfer(&self.p1, &self.p2, inliers, h));
        }
    }

    fn residual_sq(&self, model: &DMat3, i: usize) -> f64 {
        apply_homography(model, self.p1[i])
            .map_or(f64::INFINITY, |q| (q - self.p2[i]).length_squared())
    }
}
