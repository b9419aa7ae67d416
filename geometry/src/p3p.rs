//! Perspective-three-point: the camera poses that see three known world points along three
//! given rays. Follows Lambda Twist (Persson & Nordberg, ECCV 2018) in its maths — reduce
//! the three distance equations to a degenerate conic, split it into two planes, solve a
//! quadratic on each — and polishes the depths by Gauss-Newton.
//!
//! With unit bearings `yᵢ`, depths `λᵢ` and world points `xᵢ`, the camera-frame points
//! `λᵢ·yᵢ` must keep the world distances: `λᵢ² + λⱼ² − 2cᵢⱼλᵢλⱼ = aᵢⱼ`, `cᵢⱼ = yᵢ·yⱼ`,
//! `aᵢⱼ = ‖xᵢ − xⱼ‖²`, i.e. `ΛᵀMᵢⱼΛ = aᵢⱼ`. Eliminating the right-hand sides gives two
//! homogeneous conics `D₁ = a₂₃M₁₂ − a₁₂M₂₃`, `D₂ = a₂₃M₁₃ − a₁₃M₂₃`; every member of the
//! pencil `D₁ + γD₂` vanishes on the solutions, and a `γ` making it singular (a cubic) leaves
//! a pair of planes `(e₊ ± s·e₋)·Λ = 0` from its eigen-decomposition.

use alloc::vec::Vec;
use glam::{DMat3, DVec3};

use crate::degeneracy::check_spread3;
use crate::error::{GeometryError, Result};
use crate::kabsch::procrustes;
use crate::linalg::sym_eigen3;
use crate::math::{self, is_positive};
use crate::point::{Point3, check_pairs, finite3};
use crate::poly::{cubic_real_roots, quadratic_real_roots};
use crate::transform::RigidTransform;

/// All camera poses (world → camera, `x_cam = R·X + t`) under which each `world[i]` lies
/// in front of the camera on the ray `bearings[i]` (any non-zero length): up to four.
///
/// # Errors
/// Exactly three correspondences are needed ([`GeometryError::TooFewCorrespondences`] below,
/// [`GeometryError::InvalidParameter`] above); [`GeometryError::NonFinite`];
/// [`GeometryError::InvalidParameter`] for a zero bearing; [`GeometryError::CoincidentPoints`]
/// / [`GeometryError::CollinearPoints`] for degenerate world points;
/// [`GeometryError::NoSolution`] when no real pose exists.
pub fn p3p<B: Point3, W: Point3>(bearings: &[B], world: &[W]) -> Result<Vec<RigidTransform>> {
    check_pairs("bearings", bearings.len(), "world", world.len(), 3)?;
    if bearings.len() > 3 {
        return Err(GeometryError::InvalidParameter {
            name: "bearings.len()",
            value: bearings.len() as f64,
        });
    }
    let b = finite3(bearings, "bearings")?;
    let w = finite3(world, "world")?;
    check_spread3(&w, "world")?;
    let mut y = [DVec3::ZERO; 3];
    for (k, v) in b.iter().enumerate() {
        if !is_positive(v.length_squared()) {
            return Err(GeometryError::InvalidParameter {
                name: "bearings",
                value: 0.0,
            });
        }
        y[k] = v.normalize();
    }
    let mut out = Vec::new();
    solve(&y, &[w[0], w[1], w[2]], &mut out);
    if out.is_empty() {
        return Err(GeometryError::NoSolution { solver: "p3p" });
    }
    Ok(out)
}

fn sym(diag: [f64; 3], off01: f64, off02: f64, off12: f64) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(diag[0], off01, off02),
        DVec3::new(off01, diag[1], off12),
        DVec3::new(off02, off12, diag[2]),
    )
}

fn adjugate(m: &DMat3) -> DMat3 {
    let (c0, c1, c2) = (m.x_axis, m.y_axis, m.z_axis);
    DMat3::from_cols(c1.cross(c2), c2.cross(c0), c0.cross(c1)).transpose()
}

fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

fn quad(m: &DMat3, u: DVec3, v: DVec3) -> f64 {
    u.dot(*m * v)
}

/// The solver proper on unit bearings; pushes every valid pose into `out` (nothing for a
/// degenerate configuration).
pub(crate) fn solve(y: &[DVec3; 3], x: &[DVec3; 3], out: &mut Vec<RigidTransform>) {
    let (c12, c13, c23) = (y[0].dot(y[1]), y[0].dot(y[2]), y[1].dot(y[2]));
    let a12 = (x[0] - x[1]).length_squared();
    let a13 = (x[0] - x[2]).length_squared();
    let a23 = (x[1] - x[2]).length_squared();
    if !(is_positive(a12) && is_positive(a13) && is_positive(a23)) {
        return;
    }
    let m12 = sym([1.0, 1.0, 0.0], -c12, 0.0, 0.0);
    let m13 = sym([1.0, 0.0, 1.0], 0.0, -c13, 0.0);
    let m23 = sym([0.0, 1.0, 1.0], 0.0, 0.0, -c23);
    let d1 = m12 * a23 - m23 * a12;
    let d2 = m13 * a23 - m23 * a13;

    // det(D₁ + γD₂) = c₀ + c₁γ + c₂γ² + c₃γ³. Solve in whichever of γ or 1/γ keeps the
    // leading coefficient the larger one.
    let c0 = d1.determinant();
    let c1 = trace(&(adjugate(&d1) * d2));
    let c2 = trace(&(adjugate(&d2) * d1));
    let c3 = d2.determinant();
    let flipped = c0.abs() > c3.abs();
    let (roots, n_roots) = if flipped {
        cubic_real_roots(c0, c1, c2, c3)
    } else {
        cubic_real_roots(c3, c2, c1, c0)
    };

    // Pick the root whose singular conic is best conditioned: its null eigenvalue smallest
    // relative to the other two, which should have opposite signs.
    let mut best: Option<(f64, DMat3, DMat3)> = None;
    for &g in &roots[..n_roots] {
        let (d0, other) = if flipped {
            (d1 * g + d2, if g.abs() <= 1.0 { d1 } else { d2 })
        } else {
            (d1 + d2 * g, if g.abs() <= 1.0 { d2 } else { d1 })
        };
        let Some((values, _)) = sym_eigen3(&d0) else {
            continue;
        };
        let mut v = values.to_array();
        v.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
        let badness = if v[1] * v[2] < 0.0 {
            v[0].abs() / v[1].abs()
        } else {
            f64::INFINITY
        };
        if best.as_ref().is_none_or(|(b, _, _)| badness < *b) {
            best = Some((badness, d0, other));
        }
    }
    let Some((badness, d0, other)) = best else {
        return;
    };
    if !badness.is_finite() {
        return;
    }
    let Some((values, vectors)) = sym_eigen3(&d0) else {
        return;
    };
    let cols = [vectors.x_axis, vectors.y_axis, vectors.z_axis];
    let vals = values.to_array();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| vals[a].abs().total_cmp(&vals[b].abs()));
    let (i_a, i_b) = (idx[1], idx[2]);
    let (pos, neg) = if vals[i_a] > 0.0 {
        (i_a, i_b)
    } else {
        (i_b, i_a)
    };
    let s = math::sqrt(-vals[neg] / vals[pos]);
    let (e_pos, e_neg) = (cols[pos], cols[neg]);

    let mut depths: Vec<DVec3> = Vec::new();
    for sign in [1.0, -1.0] {
        let normal = e_pos - e_neg * (sign * s);
        for d in plane_directions(normal, &other) {
            if let Some(lambda) =
                scale_depths(d, [a12, a13, a23], [c12, c13, c23], [&m12, &m13, &m23])
            {
                let duplicate = depths
                    .iter()
                    .any(|l| (*l - lambda).length() <= 1e-9 * lambda.length());
                if !duplicate {
                    depths.push(lambda);
                }
            }
        }
    }
    for lambda in depths {
        let cam = [y[0] * lambda.x, y[1] * lambda.y, y[2] * lambda.z];
        let pairs = (0..3).map(|k| (x[k], cam[k], 1.0));
        if let Some(fit) = procrustes(pairs, false) {
            out.push(fit.rigid());
        }
    }
}

/// The (up to two) directions in the plane `normal·Λ = 0` on which the conic `other`
/// vanishes.
fn plane_directions(normal: DVec3, other: &DMat3) -> Vec<DVec3> {
    let Some(n) = normal.try_normalize() else {
        return Vec::new();
    };
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    // other(αu + βv) = A·α² + 2B·αβ + C·β²; solve for α/β or β/α, whichever is stable.
    let (a, b, c) = (quad(other, u, u), quad(other, u, v), quad(other, v, v));
    let mut dirs = Vec::new();
    if a.abs() >= c.abs() {
        let (r, k) = quadratic_real_roots(a, 2.0 * b, c);
        for &t in &r[..k] {
            dirs.push(u * t + v);
        }
    } else {
        let (r, k) = quadratic_real_roots(c, 2.0 * b, a);
        for &t in &r[..k] {
            dirs.push(u + v * t);
        }
    }
    dirs
}

/// Scales a depth direction onto the distance equations (all depths positive), then
/// polishes it by Gauss-Newton; `None` if it cannot be a solution.
fn scale_depths(d: DVec3, a: [f64; 3], c: [f64; 3], m: [&DMat3; 3]) -> Option<DVec3> {
    let d = if d.min_element() > 0.0 {
        d
    } else if d.max_element() < 0.0 {
        -d
    } else {
        return None;
    };
    let denom = quad(m[0], d, d) + quad(m[1], d, d) + quad(m[2], d, d);
    let total = a[0] + a[1] + a[2];
    if !is_positive(denom) {
        return None;
    }
    let mut l = d * math::sqrt(total / denom);
    let residual = |l: DVec3| {
        DVec3::new(
            l.x * l.x + l.y * l.y - 2.0 * c[0] * l.x * l.y - a[0],
            l.x * l.x + l.z * l.z - 2.0 * c[1] * l.x * l.z - a[1],
            l.y * l.y + l.z * l.z - 2.0 * c[2] * l.y * l.z - a[2],
        )
    };
    let mut f = residual(l);
    for _ in 0..5 {
        // Rows are the gradients of the three equations.
        let j = DMat3::from_cols(
            DVec3::new(2.0 * (l.x - c[0] * l.y), 2.0 * (l.x - c[1] * l.z), 0.0),
            DVec3::new(2.0 * (l.y - c[0] * l.x), 0.0, 2.0 * (l.y - c[2] * l.z)),
            DVec3::new(0.0, 2.0 * (l.z - c[1] * l.x), 2.0 * (l.z - c[2] * l.y)),
        );
        if j.determinant().abs() < 1e-300 {
            break;
        }
        let next = l - j.inverse() * f;
        let f_next = residual(next);
        if f_next.is_nan() || f_next.length_squared() >= f.length_squared() {
            break;
        }
        (l, f) = (next, f_next);
    }
    // Spurious roots of an ill-conditioned pencil do not satisfy the equations.
    let ok = l.min_element() > 0.0 && f.length() <= 1e-6 * total;
    ok.then_some(l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::so3_exp;
    use crate::metrics::rotation_error_deg;

    #[test]
    fn recovers_a_known_pose_among_its_solutions() {
        let pose = RigidTransform::new(
            so3_exp(DVec3::new(0.3, -0.5, 0.2)),
            DVec3::new(0.1, -0.3, 4.0),
        );
        let world = [
            DVec3::new(-1.0, -0.5, 0.3),
            DVec3::new(1.2, -0.2, -0.4),
            DVec3::new(0.1, 1.0, 0.8),
        ];
        let bearings: Vec<DVec3> = world.iter().map(|x| pose.apply(*x) * 3.0).collect();
        let sols = p3p(&bearings, &world).expect("solutions");
        assert!(!sols.is_empty() && sols.len() <= 4);
        let best = sols
            .iter()
            .map(|s| {
                rotation_error_deg(&pose.rotation, &s.rotation)
                    + (s.translation - pose.translation).length()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-8, "{best}");
        // Every returned pose explains the three rays.
        for s in &sols {
            for (x, b) in world.iter().zip(&bearings) {
                let cam = s.apply(*x);
                assert!(cam.normalize().cross(b.normalize()).length() < 1e-8);
                assert!(cam.z > 0.0);
            }
        }
    }

    #[test]
    fn named_errors() {
        let w = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let b = [DVec3::Z; 3];
        assert!(matches!(
            p3p(&b[..2], &w[..2]),
            Err(GeometryError::TooFewCorrespondences { .. })
        ));
        let line = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        assert_eq!(
            p3p(&b, &line),
            Err(GeometryError::CollinearPoints { input: "world" })
        );
        let zero = [DVec3::ZERO, DVec3::Z, DVec3::Z];
        assert!(matches!(
            p3p(&zero, &w),
            Err(GeometryError::InvalidParameter {
                name: "bearings",
                ..
            })
        ));
    }
}
